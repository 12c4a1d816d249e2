// Concat fast path: like concat.wgsl, in vec4 words, each invocation copying a run of 4 vec4s
// (16 words). The op uses it when every run stays inside one chunk (chunk % 16 == 0) and the
// output column offset and row length are whole vec4s. On lavapipe a storage access costs the
// same per lane whatever its width, and the index division is paid once per run, not per word.

#include "ConcatParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<vec4<u32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<u32>>;
@group(0) @binding(2) var<uniform> p: ConcatParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i4 = (flat(gid, 64u)) * 4u;
    if (i4 >= p.n) { return; }
    let o = i4 / p.chunk;
    let base = o * p.out_chunk + p.offset + (i4 - o * p.chunk);
    for (var k = 0u; k < 4u; k++) {
        if (i4 + k < p.n) {
            y[base + k] = x[i4 + k];
        }
    }
}
