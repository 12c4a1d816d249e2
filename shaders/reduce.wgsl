// The ONNX reductions over a set of axes. The input is viewed with adjacent axes of the same
// role merged (ops::reduce::Reduce::merged); kept axes index the output, reduced axes
// (red_shape > 1 there, kept axes 1) are visited in a loop per output element. KIND (ops::reduce::ReduceKind): 0 mean, 1 sum, 2 sum of squares, 3 L1, 4 L2,
// 5 max, 6 min, 7 product, 8 log of the sum, 9 log-sum-exp (the maximum subtracted first, so
// large values do not overflow).

override KIND: u32 = 0u;

#include "ReduceParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: ReduceParams;

// The reduced elements of one output are visited in row-major order with an odometer over the
// reduced axes (idx, carried from the last axis): no division per element.
var<private> idx: array<u32, 8>;
var<private> off: u32;

fn start(base: u32) {
    for (var k = 0u; k < 8u; k++) { idx[k] = 0u; }
    off = base;
}

// Steps `off` to the next reduced element.
fn advance() {
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let s = p.red_shape[k / 4][k % 4];
        let st = p.strides[k / 4][k % 4];
        idx[k] = idx[k] + 1u;
        off = off + st;
        if (idx[k] < s) { return; }
        off = off - s * st;
        idx[k] = 0u;
    }
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n) { return; }
    var rem = i;
    var base = 0u;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let s = p.out_shape[k / 4][k % 4];
        base = base + (rem % s) * p.strides[k / 4][k % 4];
        rem = rem / s;
    }
    if (KIND == 5u || KIND == 6u || KIND == 9u) {
        // max / min (log-sum-exp: its first pass)
        var m = x[base];
        start(base);
        for (var r = 1u; r < p.count; r = r + 1u) {
            advance();
            let v = x[off];
            if (KIND == 6u) { m = min(m, v); } else { m = max(m, v); }
        }
        if (KIND != 9u) {
            y[i] = m;
            return;
        }
        // all -inf (or an inf): the result is that value
        if (abs(m) > 3.4028235e38) {
            y[i] = m;
            return;
        }
        var s = 0.0;
        start(base);
        for (var r = 0u; r < p.count; r = r + 1u) {
            s = s + exp(x[off] - m);
            advance();
        }
        y[i] = m + log(s);
        return;
    }
    var acc = 0.0;
    if (KIND == 7u) { acc = 1.0; }
    start(base);
    for (var r = 0u; r < p.count; r = r + 1u) {
        let v = x[off];
        advance();
        if (KIND == 2u || KIND == 4u) {
            acc = acc + v * v;
        } else if (KIND == 3u) {
            acc = acc + abs(v);
        } else if (KIND == 7u) {
            acc = acc * v;
        } else {
            acc = acc + v;
        }
    }
    switch KIND {
        case 0u: { y[i] = acc / f32(p.count); }
        case 4u: { y[i] = sqrt(acc); }
        case 8u: { y[i] = log(acc); }
        default: { y[i] = acc; }
    }
}
