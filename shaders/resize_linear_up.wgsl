// Resize fast path: bilinear upscale of the two trailing dims by an integer factor S (2, 4 or
// 8) with half-pixel centres and clamped edges (ONNX half_pixel / pytorch_half_pixel,
// PyTorch's interpolate(scale_factor=S or size=S x, mode="bilinear", align_corners=False);
// SegFormer's decoder upsamples by 2, 4 and 8). Along each dim output S i + r reads
// (-f) x[i-1] + (1+f) x[i] where f = (r + 0.5) / S - 0.5 < 0, else (1-f) x[i] + f x[i+1],
// indices clamped: the sums of the op's tap tables, which the op checks before taking this
// path. Each invocation takes one vec4 of an input row and writes the S x S vec4s of output it
// becomes, from the vec4s at, before and after it in the rows above, at and below: 9
// contiguous vec4 loads per 16 S^2 outputs instead of the plane kernel's 4 gathers per output.
// S is a pipeline constant, so the loops unroll and every index below is a constant.

override S: u32 = 2u;

#include "Double2xParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Double2xParams;

// The offset of phase r between the two taps: negative reads the lower neighbour.
fn phase(r: u32) -> f32 {
    return (f32(r) + 0.5) / f32(S) - 0.5;
}

// One input row's 4 S horizontal outputs around its vec4 q, as S vec4s.
fn row_up(r: u32, q: u32) -> array<vec4<f32>, 8> {
    let base = r * p.w4;
    let c = x[base + q];
    // The neighbours' values, clamped to the row (the loads stay in bounds at both ends).
    let l = select(x[base + max(q, 1u) - 1u].w, c.x, q == 0u);
    let n = select(x[base + min(q + 1u, p.w4 - 1u)].x, c.w, q + 1u == p.w4);
    let px = array<f32, 6>(l, c.x, c.y, c.z, c.w, n);
    var out: array<vec4<f32>, 8>;
    for (var m = 0u; m < S; m++) {
        var v = vec4<f32>(0.0);
        for (var e = 0u; e < 4u; e++) {
            let t = 4u * m + e;
            let j = t / S + 1u; // px index of input pixel t / S
            let f = phase(t % S);
            if (f < 0.0) {
                v[e] = -f * px[j - 1u] + (1.0 + f) * px[j];
            } else {
                v[e] = (1.0 - f) * px[j] + f * px[j + 1u];
            }
        }
        out[m] = v;
    }
    return out;
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n4) { return; }
    let q = i % p.w4;
    let row = i / p.w4; // plane * in_h + iy
    let iy = row % p.in_h;
    let above = row_up(select(row - 1u, row, iy == 0u), q);
    let at = row_up(row, q);
    let below = row_up(select(row + 1u, row, iy + 1u == p.in_h), q);
    // output rows S row + rr (same plane: out_h = S in_h), each S w4 vec4s long
    for (var rr = 0u; rr < S; rr++) {
        let f = phase(rr);
        let o = (S * row + rr) * (S * p.w4) + S * q;
        for (var m = 0u; m < S; m++) {
            if (f < 0.0) {
                y[o + m] = -f * above[m] + (1.0 + f) * at[m];
            } else {
                y[o + m] = (1.0 - f) * at[m] + f * below[m];
            }
        }
    }
}
