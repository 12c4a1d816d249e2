// Pad (ONNX modes constant, reflect, edge, wrap): every output element decodes its multi-index,
// moves each coordinate by the axis' begin pad (negative pads crop) and maps it back into the
// input by MODE; in constant mode a coordinate outside the input gives `value`.
// MODE: 0 constant, 1 reflect, 2 edge, 3 wrap.

override MODE: u32 = 0u;

#include "PadParams"

@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<uniform> p: PadParams;

// `c` modulo `m` in [0, m), with only non-negative operands to `%` (a negative dividend's
// remainder came out wrong on lavapipe: tests/ops_layout_ops.rs).
fn wrap(c: i32, m: i32) -> i32 {
    let up = select(0, ((-c) / m + 1) * m, c < 0);
    return (c + up) % m;
}

// Coordinate `c` of an axis of size `d` mapped into [0, d); -1: outside (constant mode).
fn source(c: i32, d: i32) -> i32 {
    if (c >= 0 && c < d) { return c; }
    if (MODE == 0u) { return -1; }
    if (MODE == 2u) { return clamp(c, 0, d - 1); }
    if (MODE == 3u) { return wrap(c, d); }
    if (d == 1) { return 0; }
    let period = 2 * (d - 1);
    let m = wrap(c, period);
    return select(m, period - m, m >= d);
}

fn element(i: u32) {
    var rem = i;
    var s = 0;
    var stride = 1;
    var inside = true;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let size = p.out_shape[k / 4][k % 4];
        let d = i32(p.in_shape[k / 4][k % 4]);
        let c = source(i32(rem % size) - p.begin[k / 4][k % 4], d);
        rem = rem / size;
        inside = inside && c >= 0;
        s = s + c * stride;
        stride = stride * d;
    }
    dst[i] = select(p.value, src[u32(max(s, 0))], inside);
}

#include "common/elements.wgsl"
