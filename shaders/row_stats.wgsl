// Per-row statistics over the trailing `len` elements (LayerNormalization's optional outputs):
// INV_STD = 0: the mean; INV_STD = 1: 1 / sqrt(variance + eps). One invocation per row, two
// passes (mean, then centred squares) as the reference computes them.

override INV_STD: u32 = 0u;

#include "StatsParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: StatsParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let r = flat(gid, 64u);
    if (r >= p.rows) { return; }
    let base = r * p.len;
    var s = 0.0;
    for (var i = 0u; i < p.len; i = i + 1u) { s = s + x[base + i]; }
    let mean = s / f32(p.len);
    if (INV_STD == 0u) {
        y[r] = mean;
        return;
    }
    var q = 0.0;
    for (var i = 0u; i < p.len; i = i + 1u) {
        let d = x[base + i] - mean;
        q = q + d * d;
    }
    y[r] = 1.0 / sqrt(q / f32(p.len) + p.eps);
}
