// Elementwise binary ops with numpy broadcasting over up to 8 dimensions:
// out[i] = a[ia] op b[ib], where ia, ib come from the output coordinate and per-input strides
// (stride 0 on broadcast dimensions). OP: 0 add, 1 sub, 2 mul, 3 div, 4 pow, 5 max, 6 min,
// 7 prelu (b: the slope), 8 mod (the divisor's sign, ONNX fmod=0), 9 fmod (C fmod, fmod=1);
// bool results as 0.0 / 1.0: 10 equal, 11 less, 12 less-or-equal, 13 greater, 14 greater-or-equal,
// and on bool operands (nonzero is true) 15 and, 16 or, 17 xor.

// Each invocation computes RUN consecutive elements of the last axis (RUN divides its size), so
// the coordinate decode (an integer division per axis, scalar per lane on a CPU) is paid once
// per run.

override OP: u32 = 0u;
override RUN: u32 = 1u;

#include "BinaryParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<uniform> p: BinaryParams;

fn is_inf(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7fffffffu) == 0x7f800000u;
}

// A zero with v's sign (by bits: compilers may fold x * 0.0 to +0).
fn signed_zero(v: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(v) & 0x80000000u);
}

// C fmod: x - trunc(x / y) * y in one rounding (fma), the dividend's sign on a zero remainder;
// a finite x over an infinite y is x (the product would be inf * 0 = NaN).
fn fmod_c(x: f32, y: f32) -> f32 {
    if (is_inf(y) && !is_inf(x)) { return x; }
    let r = fma(-trunc(x / y), y, x);
    return select(r, signed_zero(x), r == 0.0);
}

fn combine(x: f32, y: f32) -> f32 {
    switch OP {
        case 0u: { return x + y; }
        case 1u: { return x - y; }
        case 2u: { return x * y; }
        case 3u: { return x / y; }
        case 4u: {
            // pow for negative bases with integral exponents (ONNX semantics); WGSL pow is exp2(y*log2(x)).
            let m = pow(abs(x), y);
            let odd = abs(y - 2.0 * floor(y * 0.5)) == 1.0;
            return select(m, -m, x < 0.0 && odd && floor(y) == y);
        }
        case 5u: { return max(x, y); }
        case 6u: { return min(x, y); }
        case 7u: { return select(x, x * y, x < 0.0); }
        case 8u: {
            let r = fmod_c(x, y);
            // A nonzero remainder of the other sign moves by y; a zero one takes y's sign.
            if (r != 0.0 && ((r < 0.0) != (y < 0.0))) { return r + y; }
            return select(r, signed_zero(y), r == 0.0);
        }
        case 10u: { return select(0.0, 1.0, x == y); }
        case 11u: { return select(0.0, 1.0, x < y); }
        case 12u: { return select(0.0, 1.0, x <= y); }
        case 13u: { return select(0.0, 1.0, x > y); }
        case 14u: { return select(0.0, 1.0, x >= y); }
        case 15u: { return select(0.0, 1.0, x != 0.0 && y != 0.0); }
        case 16u: { return select(0.0, 1.0, x != 0.0 || y != 0.0); }
        case 17u: { return select(0.0, 1.0, (x != 0.0) != (y != 0.0)); }
        default: { return fmod_c(x, y); }
    }
}

// The offsets into a and b of output element i: the coordinate decoded once, last axis first.
fn offsets(i: u32) -> vec2<u32> {
    var rem = i;
    var o = vec2<u32>(0u);
    for (var d = i32(p.rank) - 1; d >= 0; d = d - 1) {
        let du = u32(d);
        let dim = p.shape[du / 4u][du % 4u];
        let c = rem % dim;
        rem = rem / dim;
        o = o + c * vec2<u32>(p.a_strides[du / 4u][du % 4u], p.b_strides[du / 4u][du % 4u]);
    }
    return o;
}

@compute @workgroup_size(256) fn main(gid: Grid) {
    let inv = flat(gid, 256u);
    if (inv >= p.n) { return; }
    let i = inv * RUN;
    let o = offsets(i);
    let last = p.rank - 1u;
    let sa = p.a_strides[last / 4u][last % 4u];
    let sb = p.b_strides[last / 4u][last % 4u];
    for (var j = 0u; j < RUN; j++) {
        out[i + j] = combine(a[o.x + j * sa], b[o.y + j * sb]);
    }
}

// The vec4 entry, for two operands of the output's own shape (no broadcast) and whole vec4s:
// 4 vec4s per invocation, no coordinate decode (on lavapipe a storage access is a per-lane loop
// whatever its width). p.n counts vec4s here. Only the vec4 entries use a4 / b4 / out4 (main_s4
// reads b as scalars), so the shared binding slots never meet in one pipeline.
@group(0) @binding(0) var<storage, read> a4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> b4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

fn combine4(x: vec4<f32>, y: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(combine(x.x, y.x), combine(x.y, y.y), combine(x.z, y.z), combine(x.w, y.w));
}

@compute @workgroup_size(16) fn main_v4(gid: Grid) {
    let i4 = (flat(gid, 16u)) * 4u;
    for (var k = 0u; k < 4u; k++) {
        if (i4 + k < p.n) {
            out4[i4 + k] = combine4(a4[i4 + k], b4[i4 + k]);
        }
    }
}

// The broadcast entries, for a last axis (of the shape with mergeable axes merged) of whole
// vec4s: each invocation computes RUN vec4s of it (RUN divides its vec4 count), the coordinate
// decoded once. p.n counts invocations; the offsets are in elements (multiples of 4 on an
// operand contiguous along the last axis).
// main_b4: both operands contiguous along the last axis (a row broadcast such as [W] onto
// [N, C, H, W], or [N, 1, H, W] onto [N, C, H, W]).
@compute @workgroup_size(64) fn main_b4(gid: Grid) {
    let inv = flat(gid, 64u);
    if (inv >= p.n) { return; }
    let i = inv * RUN * 4u;
    let o = offsets(i) / 4u;
    for (var j = 0u; j < RUN; j++) {
        out4[i / 4u + j] = combine4(a4[o.x + j], b4[o.y + j]);
    }
}

// main_s4: binding 0 contiguous along the last axis, binding 1 constant along it (a scalar, a
// per-channel [N, C, 1, 1] tensor, a column [.., H, 1]): one scalar load per run. SWAP 1: the
// operands were bound the other way round (the scalar side is the op's first operand).
override SWAP: u32 = 0u;

@compute @workgroup_size(64) fn main_s4(gid: Grid) {
    let inv = flat(gid, 64u);
    if (inv >= p.n) { return; }
    let i = inv * RUN * 4u;
    let o = offsets(i);
    let y = vec4<f32>(b[o.y]);
    for (var j = 0u; j < RUN; j++) {
        let x = a4[o.x / 4u + j];
        out4[i / 4u + j] = select(combine4(x, y), combine4(y, x), SWAP == 1u);
    }
}
