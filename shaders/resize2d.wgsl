// Resize of the two trailing dims only (the NCHW case): every (plane, oy, ox) output sums
// cy x cx taps from the per-dim tables of resize.wgsl (idx / wts at off_y + oy, off_x + ox).
// Avoids the n-d index decomposition of the general kernel. CY / CX: the tap counts as
// pipeline constants (p.cy / p.cx), so the tap loops unroll and the vec4 components are picked
// by constant indices (a dynamic index keeps the vec4 in scratch memory on llvmpipe).

override CY: u32 = 1u;
override CX: u32 = 1u;

#include "Resize2dParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> idx: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> wts: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: Resize2dParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n) { return; }
    let ox = i % p.out_w;
    let t = i / p.out_w;
    let oy = t % p.out_h;
    let plane = t / p.out_h;
    let iy = idx[p.off_y + oy];
    let ix = idx[p.off_x + ox];
    if (iy.x < 0.0 || ix.x < 0.0) {
        y[i] = p.extrapolation;
        return;
    }
    let wy = wts[p.off_y + oy];
    let wx = wts[p.off_x + ox];
    let base = plane * p.in_h * p.in_w;
    var acc = 0.0;
    for (var a = 0u; a < CY; a = a + 1u) {
        let row = base + u32(iy[a]) * p.in_w;
        var r = 0.0;
        for (var b = 0u; b < CX; b = b + 1u) {
            r = r + wx[b] * x[row + u32(ix[b])];
        }
        acc = acc + wy[a] * r;
    }
    y[i] = acc;
}
