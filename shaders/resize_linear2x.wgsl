// Resize fast path: bilinear 2x upscale of the two trailing dims with half-pixel centres and
// clamped edges (ONNX half_pixel / pytorch_half_pixel, PyTorch's interpolate(scale_factor=2,
// mode="bilinear", align_corners=False)): along each dim output 2i is 0.25 x[i-1] + 0.75 x[i]
// and 2i+1 is 0.75 x[i] + 0.25 x[i+1], indices clamped (the op checks its tap tables say
// exactly that). Each invocation takes one vec4 of an input row and stores the 2 x 2 vec4s of
// output it becomes, from the vec4s at, before and after it in the rows above, at and below:
// 9 contiguous vec4 loads per 16 outputs instead of the plane kernel's 4 gathers per output.

#include "Double2xParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Double2xParams;

// One input row's 8 horizontal outputs around its vec4 q.
struct Row8 {
    lo: vec4<f32>,
    hi: vec4<f32>,
}

fn row8(r: u32, q: u32) -> Row8 {
    let base = r * p.w4;
    let c = x[base + q];
    // The neighbours' vec4s, clamped to the row (the loads stay in bounds at both ends).
    let l = select(x[base + max(q, 1u) - 1u].w, c.x, q == 0u);
    let n = select(x[base + min(q + 1u, p.w4 - 1u)].x, c.w, q + 1u == p.w4);
    return Row8(
        0.75 * c.xxyy + 0.25 * vec4<f32>(l, c.y, c.x, c.z),
        0.75 * c.zzww + 0.25 * vec4<f32>(c.y, c.w, c.z, n),
    );
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n4) { return; }
    let q = i % p.w4;
    let row = i / p.w4; // plane * in_h + iy
    let iy = row % p.in_h;
    let above = row8(select(row - 1u, row, iy == 0u), q);
    let at = row8(row, q);
    let below = row8(select(row + 1u, row, iy + 1u == p.in_h), q);
    // output rows 2 row and 2 row + 1 (same plane: out_h = 2 in_h), each 2 w4 vec4s long
    let o0 = (2u * row) * (2u * p.w4) + 2u * q;
    let o1 = o0 + 2u * p.w4;
    y[o0] = 0.25 * above.lo + 0.75 * at.lo;
    y[o0 + 1u] = 0.25 * above.hi + 0.75 * at.hi;
    y[o1] = 0.75 * at.lo + 0.25 * below.lo;
    y[o1 + 1u] = 0.75 * at.hi + 0.25 * below.hi;
}
