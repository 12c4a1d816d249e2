// Trilu: the upper (UPPER 1: column - row >= k) or lower (column - row <= k) triangle of every
// matrix in the last two dims is kept, the rest set to zero.

override UPPER: u32 = 1u;

#include "TriluParams"

@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<uniform> p: TriluParams;

fn element(i: u32) {
    let d = i32(i % p.cols) - i32((i / p.cols) % p.rows);
    let keep = select(d <= p.k, d >= p.k, UPPER == 1u);
    dst[i] = select(0.0, src[i], keep);
}

#include "common/elements.wgsl"
