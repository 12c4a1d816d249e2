// MaxPool / AveragePool over up to 3 spatial dims (1-D and 2-D pools pad the leading dims with 1).
// One invocation per output element; MAX selects max (1) or average (0) at pipeline creation.

override MAX: u32 = 0u;
// The kernel extents (p.kernel's), fixed per pipeline so llvmpipe unrolls the window loops.
override KZ: i32 = 1;
override KY: i32 = 1;
override KX: i32 = 1;

#include "PoolParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: PoolParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n) { return; }
    let o = p.out_size;
    let ox = i32(i % u32(o.z));
    let oy = i32((i / u32(o.z)) % u32(o.y));
    let oz = i32((i / u32(o.z * o.y)) % u32(o.x));
    let plane = i / u32(o.x * o.y * o.z);
    let sz = p.in_size;
    let base = plane * u32(sz.x * sz.y * sz.z);
    var best = -3.4028235e38;
    var found = false;
    var acc = 0.0;
    var cnt = 0;
    for (var kz = 0; kz < KZ; kz = kz + 1) {
        let z = oz * p.stride.x - p.pad_begin.x + kz * p.dilation.x;
        for (var ky = 0; ky < KY; ky = ky + 1) {
            let yy = oy * p.stride.y - p.pad_begin.y + ky * p.dilation.y;
            for (var kx = 0; kx < KX; kx = kx + 1) {
                let xx = ox * p.stride.z - p.pad_begin.z + kx * p.dilation.z;
                let inside = z >= 0 && z < sz.x && yy >= 0 && yy < sz.y && xx >= 0 && xx < sz.z;
                if (inside) {
                    let v = x[base + u32((z * sz.y + yy) * sz.z + xx)];
                    if (!found || v > best) { best = v; }
                    found = true;
                    acc = acc + v;
                    cnt = cnt + 1;
                } else if (p.include_pad != 0u) {
                    let in_pad = z >= -p.pad_begin.x && z < sz.x + p.pad_end.x
                        && yy >= -p.pad_begin.y && yy < sz.y + p.pad_end.y
                        && xx >= -p.pad_begin.z && xx < sz.z + p.pad_end.z;
                    if (in_pad) { cnt = cnt + 1; }
                }
            }
        }
    }
    if (MAX == 1u) {
        y[i] = best;
    } else {
        y[i] = acc / f32(max(cnt, 1));
    }
}
