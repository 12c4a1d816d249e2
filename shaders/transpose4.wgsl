// Strided copy fast path for transposes whose output rows come from a strided source axis
// (the attention blocks' window partition NCHW -> tokens and back): each invocation moves a
// 4 x 4 block, 4 vec4 loads along the source's contiguous axis A and 4 vec4 stores along the
// destination's last axis L, transposed in registers. strided_copy.wgsl would issue 16 scalar
// loads and stores for the same block (on lavapipe each a per-lane loop).
//
// `shape` counts blocks on A and L (their sizes / 4) and elements elsewhere; the strides are
// per step of `shape` (so 4x the element stride on A and L). Within a block: source row l
// (l = 0..3 along L) starts s + l * s_l, destination row a (along A) starts d + a * d_a.
// Every base and stride is a multiple of 4 (whole, aligned vec4s).

#include "Transpose4Params"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> src: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> dst: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Transpose4Params;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let inv = flat(gid, 64u);
    if (inv >= p.n) { return; }
    var rem = inv;
    var s = p.src_base;
    var d = p.dst_base;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let size = p.shape[k / 4][k % 4];
        let c = i32(rem % size);
        rem = rem / size;
        s = s + c * p.src_strides[k / 4][k % 4];
        d = d + c * p.dst_strides[k / 4][k % 4];
    }
    let r0 = src[u32(s) / 4u];
    let r1 = src[u32(s + p.s_l) / 4u];
    let r2 = src[u32(s + 2 * p.s_l) / 4u];
    let r3 = src[u32(s + 3 * p.s_l) / 4u];
    dst[u32(d) / 4u] = vec4<f32>(r0.x, r1.x, r2.x, r3.x);
    dst[u32(d + p.d_a) / 4u] = vec4<f32>(r0.y, r1.y, r2.y, r3.y);
    dst[u32(d + 2 * p.d_a) / 4u] = vec4<f32>(r0.z, r1.z, r2.z, r3.z);
    dst[u32(d + 3 * p.d_a) / 4u] = vec4<f32>(r0.w, r1.w, r2.w, r3.w);
}
