// Resize fast path: nearest-neighbour 2x upscale of the two trailing dims, where output
// (y, x) reads input (y / 2, x / 2) (the op checks its tap tables say exactly that). Each
// invocation loads one vec4 of an input row and stores the 2 x 2 vec4s it becomes: one storage
// load per 16 outputs (on lavapipe a storage access costs the same per lane whatever its width).

#include "Double2xParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Double2xParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n4) { return; }
    let q = i % p.w4;
    let row = i / p.w4; // plane * in_h + iy
    let v = x[i];
    let lo = v.xxyy;
    let hi = v.zzww;
    // output rows 2 row and 2 row + 1 (same plane: out_h = 2 in_h), each 2 w4 vec4s long
    let o0 = (2u * row) * (2u * p.w4) + 2u * q;
    let o1 = o0 + 2u * p.w4;
    y[o0] = lo;
    y[o0 + 1u] = hi;
    y[o1] = lo;
    y[o1 + 1u] = hi;
}
