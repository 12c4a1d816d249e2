// Concat, one dispatch per input: input i viewed as [outer, chunk] (chunk = its axis length
// times the inner size) is copied into the output [outer, out_chunk] at column `offset`.
// Words are copied as u32, so f32, u32 and i32 tensors all work, bit-exactly.

#include "ConcatParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<u32>;
@group(0) @binding(1) var<storage, read_write> y: array<u32>;
@group(0) @binding(2) var<uniform> p: ConcatParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    let o = i / p.chunk;
    y[o * p.out_chunk + p.offset + (i - o * p.chunk)] = x[i];
}
