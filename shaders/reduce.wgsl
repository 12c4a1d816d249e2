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
        acc = fold4(vec4<f32>(acc), vec4<f32>(x[off])).x;
        advance();
    }
    y[i] = finish4(vec4<f32>(acc), p.count).x;
}

// One value into the accumulator (per component; every kind but log-sum-exp).
fn fold4(acc: vec4<f32>, v: vec4<f32>) -> vec4<f32> {
    switch KIND {
        case 2u, 4u: { return acc + v * v; }
        case 3u: { return acc + abs(v); }
        case 5u: { return max(acc, v); }
        case 6u: { return min(acc, v); }
        case 7u: { return acc * v; }
        default: { return acc + v; }
    }
}

// Two partial accumulators into one.
fn merge4(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    switch KIND {
        case 5u: { return max(a, b); }
        case 6u: { return min(a, b); }
        case 7u: { return a * b; }
        default: { return a + b; }
    }
}

fn finish4(acc: vec4<f32>, count: u32) -> vec4<f32> {
    switch KIND {
        case 0u: { return acc / f32(count); }
        case 4u: { return sqrt(acc); }
        case 8u: { return log(acc); }
        default: { return acc; }
    }
}

// The vec4 entries, for a view [outer, len, inner] reducing len (one reduced axis after
// merging; not log-sum-exp): 4 values per storage load. q.inner counts vec4s in main_cols4.
// Only they use x4 / y4 / q.
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y4: array<vec4<f32>>;
#include "RowParams"
@group(0) @binding(2) var<uniform> q: RowParams;

// The accumulator over the `count` vec4s at start + k * stride.
fn reduce4(start: u32, stride: u32, count: u32) -> vec4<f32> {
    let v = x4[start];
    // After one value: the value itself, or folded into 0 where the kind transforms it.
    var acc = select(v, fold4(vec4<f32>(0.0), v), KIND == 2u || KIND == 3u || KIND == 4u);
    for (var k = 1u; k < count; k++) {
        acc = fold4(acc, x4[start + k * stride]);
    }
    return acc;
}

// main_cols4 (inner % 4 == 0): 4 neighbouring outputs per invocation.
@compute @workgroup_size(64) fn main_cols4(gid: Grid) {
    let g = flat(gid, 64u);
    if (g >= q.rows) { return; }
    let o = g / q.inner;
    let base = o * q.len * q.inner + (g - o * q.inner);
    y4[g] = finish4(reduce4(base, q.inner, q.len), q.len);
}

// main_row4 (inner == 1, len % 4 == 0): a contiguous row per invocation, its 4 lanes merged.
@compute @workgroup_size(64) fn main_row4(gid: Grid) {
    let r = flat(gid, 64u);
    if (r >= q.rows) { return; }
    let a = reduce4(r * (q.len / 4u), 1u, q.len / 4u);
    let m = merge4(merge4(vec4<f32>(a.x), vec4<f32>(a.y)), merge4(vec4<f32>(a.z), vec4<f32>(a.w)));
    y[r] = finish4(m, q.len).x;
}
