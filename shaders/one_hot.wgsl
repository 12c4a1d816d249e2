// OneHot: the output is the indices' shape with `depth` inserted at the axis, viewed as
// (outer, depth, inner); out[o, d, i] = values[1] where indices[o, i] (truncated; negative
// counts from depth) is d, else values[0].

#include "OneHotParams"

@group(0) @binding(0) var<storage, read> indices: array<f32>;
@group(0) @binding(1) var<storage, read> values: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(3) var<uniform> p: OneHotParams;

fn element(i: u32) {
    let inner = i % p.inner;
    let t = i / p.inner;
    let d = i32(t % p.depth);
    let o = t / p.depth;
    var j = i32(trunc(indices[o * p.inner + inner]));
    if (j < 0) { j = j + i32(p.depth); }
    dst[i] = select(values[0], values[1], j == d);
}

#include "common/elements.wgsl"
