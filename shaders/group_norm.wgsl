// GroupNormalization / InstanceNormalization, pass 2: one invocation per element of x viewed
// as [rows = N * groups, len = channels per group * spatial],
// y = (x - mean[row]) * inv_std[row] * scale[c] + bias[c], c the element's channel, or its
// group where PER_GROUP = 1 (GroupNormalization opset 18: scale and bias per group).

override PER_GROUP: u32 = 0u;

#include "GroupNormParams"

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
    let g = r % p.groups;
    var c = g * p.cpg + (i - r * p.len) / p.spatial;
    if (PER_GROUP == 1u) { c = g; }
    y[i] = (x[i] - stats[2u * r]) * stats[2u * r + 1u] * scale[c] + bias[c];
}
