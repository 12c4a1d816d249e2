// CumSum along one axis of a tensor viewed as [outer, len, inner]: one invocation per
// (outer, inner) row, a sequential scan over its `len` elements. EXCLUSIVE 1: an element is
// left out of its own sum; REVERSE 1: the scan runs from the row's end.

override EXCLUSIVE: u32 = 0u;
override REVERSE: u32 = 0u;

#include "RowParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: RowParams;

fn row(r: u32, base: u32) {
    var acc = 0.0;
    for (var j = 0u; j < p.len; j++) {
        var k = j;
        if (REVERSE == 1u) { k = p.len - 1u - j; }
        let i = base + k * p.inner;
        let v = x[i];
        if (EXCLUSIVE == 1u) {
            y[i] = acc;
            acc += v;
        } else {
            acc += v;
            y[i] = acc;
        }
    }
}

#include "common/rows.wgsl"
