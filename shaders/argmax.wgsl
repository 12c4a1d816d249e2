// ArgMax / ArgMin along one axis of a tensor viewed as [outer, len, inner], u32 indices out.
// One invocation per (outer, inner) row; neighbouring invocations read neighbouring elements.
// Ties keep the first index (ONNX select_last_index = 0) or the last (LAST = 1).
// MIN 1: ArgMin.

override LAST: u32 = 0u;
override MIN: u32 = 0u;

#include "RowParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<u32>;
@group(0) @binding(2) var<uniform> p: RowParams;

fn row(r: u32, base: u32) {
    var best = x[base];
    var arg = 0u;
    for (var k = 1u; k < p.len; k++) {
        var v = x[base + k * p.inner];
        var b = best;
        if (MIN == 1u) { v = -v; b = -b; }
        if (v > b || (LAST == 1u && v == b)) {
            best = x[base + k * p.inner];
            arg = k;
        }
    }
    y[r] = arg;
}

#include "common/rows.wgsl"
