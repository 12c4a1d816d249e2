// Inference BatchNormalization over [N, C, inner]: y = (x - mean[c]) / sqrt(var[c] + eps) *
// scale[c] + bias[c]; one invocation per element.

#include "BnParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> scale: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read> mean: array<f32>;
@group(0) @binding(4) var<storage, read> var_: array<f32>;
@group(0) @binding(5) var<storage, read_write> y: array<f32>;
@group(0) @binding(6) var<uniform> p: BnParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.total) { return; }
    let c = (i / p.inner) % p.c;
    y[i] = (x[i] - mean[c]) * (scale[c] / sqrt(var_[c] + p.eps)) + bias[c];
}
