// The ONNX reductions over a set of axes. The input is viewed as `shape` (full rank); kept axes
// index the output, reduced axes (red_shape > 1 there, kept axes 1) are visited in a loop per
// output element. KIND (ops::reduce::ReduceKind): 0 mean, 1 sum, 2 sum of squares, 3 L1, 4 L2,
// 5 max, 6 min, 7 product, 8 log of the sum, 9 log-sum-exp (the maximum subtracted first, so
// large values do not overflow).

override KIND: u32 = 0u;

#include "ReduceParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: ReduceParams;

// Offset of the r-th reduced element from the output element's base offset.
fn offset(base: u32, r: u32) -> u32 {
    var q = r;
    var off = base;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let s = p.red_shape[k / 4][k % 4];
        off = off + (q % s) * p.strides[k / 4][k % 4];
        q = q / s;
    }
    return off;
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
        for (var r = 1u; r < p.count; r = r + 1u) {
            let v = x[offset(base, r)];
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
        for (var r = 0u; r < p.count; r = r + 1u) {
            s = s + exp(x[offset(base, r)] - m);
        }
        y[i] = m + log(s);
        return;
    }
    var acc = 0.0;
    if (KIND == 7u) { acc = 1.0; }
    for (var r = 0u; r < p.count; r = r + 1u) {
        let v = x[offset(base, r)];
        switch KIND {
            case 2u, 4u: { acc = acc + v * v; }
            case 3u: { acc = acc + abs(v); }
            case 7u: { acc = acc * v; }
            default: { acc = acc + v; }
        }
    }
    switch KIND {
        case 0u: { y[i] = acc / f32(p.count); }
        case 4u: { y[i] = sqrt(acc); }
        case 8u: { y[i] = log(acc); }
        default: { y[i] = acc; }
    }
}
