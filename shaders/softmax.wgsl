// Softmax / LogSoftmax along one axis of a tensor viewed as [outer, len, inner]: one
// invocation per (outer, inner) row, three passes over its `len` elements (max, sum of exp,
// write), so the result is numerically stable and barrier-free. Neighbouring invocations read
// neighbouring `inner` elements, so loads stay coalesced for inner > 1.
// LOG 0: softmax, 1: log-softmax.

override LOG: u32 = 0u;

#include "RowParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: RowParams;

fn row(r: u32, base: u32) {
    var m = x[base];
    for (var k = 1u; k < p.len; k++) {
        m = max(m, x[base + k * p.inner]);
    }
    var s = 0.0;
    for (var k = 0u; k < p.len; k++) {
        s += exp(x[base + k * p.inner] - m);
    }
    if (LOG == 1u) {
        let ls = log(s);
        for (var k = 0u; k < p.len; k++) {
            let i = base + k * p.inner;
            y[i] = x[i] - m - ls;
        }
    } else {
        let inv = 1.0 / s;
        for (var k = 0u; k < p.len; k++) {
            let i = base + k * p.inner;
            y[i] = exp(x[i] - m) * inv;
        }
    }
}

#include "common/rows.wgsl"
