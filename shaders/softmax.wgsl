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

// The vec4 entries: 4 values per storage load, and one pass for the maximum and the sum (an
// online softmax: the running sum is rescaled where the maximum grows), so each element is
// loaded twice instead of three times. Only these entries use x4 / y4.
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y4: array<vec4<f32>>;

struct Stats4 {
    m: vec4<f32>,
    s: vec4<f32>,
}

// Per component, max and sum of exp(v - max) over the `count` vec4s at start + k * stride. One
// exp per value: the smaller of (v, max) is the one exp(-|dv|) weighs; equal values (two -inf
// included) weigh 1 without computing -inf - -inf.
fn stats4(start: u32, stride: u32, count: u32) -> Stats4 {
    var m = x4[start];
    var s = vec4<f32>(1.0);
    for (var k = 1u; k < count; k++) {
        let v = x4[start + k * stride];
        let d = v - m;
        let e = select(exp(-abs(d)), vec4<f32>(1.0), v == m);
        s = select(s + e, s * e + 1.0, d > vec4<f32>(0.0));
        m = max(m, v);
    }
    return Stats4(m, s);
}

fn write4(start: u32, stride: u32, count: u32, st: Stats4) {
    let ls = st.m + log(st.s);
    let inv = 1.0 / st.s;
    for (var k = 0u; k < count; k++) {
        let i = start + k * stride;
        if (LOG == 1u) {
            y4[i] = x4[i] - ls;
        } else {
            y4[i] = exp(x4[i] - st.m) * inv;
        }
    }
}

// main_cols4 (inner % 4 == 0): one invocation normalises 4 neighbouring rows (inner positions
// 4j .. 4j + 3 of one outer index), a vec4 per step along the axis. p.inner counts vec4s here
// (inner / 4), p.rows invocations.
@compute @workgroup_size(64) fn main_cols4(gid: Grid) {
    let g = flat(gid, 64u);
    if (g >= p.rows) { return; }
    let o = g / p.inner;
    let base = o * p.len * p.inner + (g - o * p.inner);
    write4(base, p.inner, p.len, stats4(base, p.inner, p.len));
}

// main_row4 (inner == 1, len % 4 == 0): one invocation per contiguous row, read as len / 4
// vec4s; the 4 lanes' statistics are combined at the end.
@compute @workgroup_size(64) fn main_row4(gid: Grid) {
    let r = flat(gid, 64u);
    if (r >= p.rows) { return; }
    let n4 = p.len / 4u;
    let st = stats4(r * n4, 1u, n4);
    let m = max(max(st.m.x, st.m.y), max(st.m.z, st.m.w));
    // A lane that saw only -inf weighs exp(-inf) = 0 (a row of only -inf is NaN, as in `main`).
    let s = dot(st.s, exp(st.m - vec4<f32>(m)));
    write4(r * n4, 1u, n4, Stats4(vec4<f32>(m), vec4<f32>(s)));
}
