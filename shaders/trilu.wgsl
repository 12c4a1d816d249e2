// Trilu: the upper (UPPER 1: column - row >= k) or lower (column - row <= k) triangle of every
// matrix in the last two dims is kept, the rest set to zero.

override UPPER: u32 = 1u;

#include "TriluParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<uniform> p: TriluParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    let d = i32(i % p.cols) - i32((i / p.cols) % p.rows);
    let keep = select(d <= p.k, d >= p.k, UPPER == 1u);
    dst[i] = select(0.0, src[i], keep);
}
