// LpNormalization along one axis of a tensor viewed as [outer, len, inner]: one invocation per
// (outer, inner) row, the row's L1 (P = 1) or L2 (P = 2) norm, then every element divided by it.

override P: u32 = 2u;

#include "RowParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: RowParams;

fn row(r: u32, base: u32) {
    var s = 0.0;
    for (var k = 0u; k < p.len; k++) {
        let v = x[base + k * p.inner];
        if (P == 1u) { s += abs(v); } else { s += v * v; }
    }
    var norm = s;
    if (P == 2u) { norm = sqrt(s); }
    for (var k = 0u; k < p.len; k++) {
        let i = base + k * p.inner;
        // A zero row stays zero (the onnx reference's result), not 0 / 0.
        y[i] = select(x[i] / norm, 0.0, norm == 0.0);
    }
}

#include "common/rows.wgsl"
