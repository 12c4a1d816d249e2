// GroupNormalization / InstanceNormalization, pass 2: one invocation per element of x viewed
// as [rows = N * groups, len = channels per group * spatial],
// y = (x - mean[row]) * inv_std[row] * scale[c] + bias[c], c the element's channel, or its
// group where PER_GROUP = 1 (GroupNormalization opset 18: scale and bias per group).

override PER_GROUP: u32 = 0u;

#include "GroupNormParams"

// Row r's channel for the element at offset k of the row: scale and bias index.
fn channel(r: u32, k: u32) -> u32 {
    let g = r % p.groups;
    if (PER_GROUP == 1u) { return g; }
    return g * p.cpg + k / p.spatial;
}

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> scale: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read> stats: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<uniform> p: GroupNormParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.rows * p.len) { return; }
    let r = i / p.len;
    let c = channel(r, i - r * p.len);
    y[i] = (x[i] - stats[2u * r]) * stats[2u * r + 1u] * scale[c] + bias[c];
}

// The vec4 entry (spatial % 4 == 0): each invocation normalises RUN vec4s of one channel
// (RUN divides spatial / 4), its statistics and parameters loaded once. Only it uses x4 / y4.
override RUN: u32 = 1u;
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> y4: array<vec4<f32>>;

@compute @workgroup_size(64) fn main_v4(gid: Grid) {
    let i = flat(gid, 64u) * RUN * 4u;
    if (i >= p.rows * p.len) { return; }
    let r = i / p.len;
    let c = channel(r, i - r * p.len);
    let m = vec4<f32>(stats[2u * r]);
    let k = stats[2u * r + 1u] * scale[c];
    let b = vec4<f32>(bias[c]);
    for (var j = 0u; j < RUN; j++) {
        y4[i / 4u + j] = (x4[i / 4u + j] - m) * k + b;
    }
}
