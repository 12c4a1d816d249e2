// Elementwise unary ops: y = f(x). OP selects the function at pipeline creation
// (override constant), so each variant compiles to straight-line code.
// 0 relu, 1 leaky_relu(alpha), 2 clip(lo, hi), 3 sigmoid, 4 tanh, 5 erf, 6 gelu (erf),
// 7 gelu (tanh approximation), 8 sqrt, 9 neg, 10 exp, 11 abs, 12 copy, 13 affine (alpha*x+beta),
// 14 hard_sigmoid(alpha, beta), 15 hard_swish, 16 elu(alpha), 17 selu(alpha, gamma),
// 18 celu(alpha), 19 softplus, 20 softsign, 21 mish, 22 log, 23 reciprocal, 24 floor, 25 ceil,
// 26 round (half to even), 27 sign, 28 sin, 29 cos; bools as 0.0 / 1.0: 30 not (of a bool),
// 31 to-bool (nonzero is true: Cast to bool)

override OP: u32 = 0u;

#include "UnaryParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: UnaryParams;

// Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), odd-extended.
fn erf_approx(v: f32) -> f32 {
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let r = 1.0 - poly * exp(-a * a);
    return select(r, -r, v < 0.0);
}

// log(1 + exp(v)) without overflow: max(v, 0) + log(1 + exp(-|v|)); where exp(-|v|) is below
// f32's epsilon the log term is exp(-|v|) itself (log(1 + e) rounds to 0 there).
fn softplus(v: f32) -> f32 {
    let e = exp(-abs(v));
    return max(v, 0.0) + select(log(1.0 + e), e, e < 1e-7);
}

// exp(v) - 1 with the small-|v| cancellation avoided (Taylor terms below 1e-3).
fn expm1(v: f32) -> f32 {
    if (abs(v) < 1e-3) { return v * (1.0 + v * (0.5 + v * (1.0 / 6.0))); }
    return exp(v) - 1.0;
}

// tanh of s >= 0 as (1 - e) / (1 + e) with e = exp(-2s): no overflow for large s.
fn tanh_pos(s: f32) -> f32 {
    let e = exp(-2.0 * s);
    return (1.0 - e) / (1.0 + e);
}

fn apply(v: f32) -> f32 {
    switch OP {
        case 0u: { return max(v, 0.0); }
        case 1u: { return select(v * p.alpha, v, v >= 0.0); }
        case 2u: { return clamp(v, p.alpha, p.beta); }
        case 3u: { return 1.0 / (1.0 + exp(-v)); }
        case 4u: { return tanh(v); }
        case 5u: { return erf_approx(v); }
        case 6u: { return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752)); }
        case 7u: { return 0.5 * v * (1.0 + tanh(0.7978845608028654 * (v + 0.044715 * v * v * v))); }
        case 8u: { return sqrt(v); }
        case 9u: { return -v; }
        case 10u: { return exp(v); }
        case 11u: { return abs(v); }
        case 13u: { return p.alpha * v + p.beta; }
        case 14u: { return clamp(p.alpha * v + p.beta, 0.0, 1.0); }
        case 15u: { return v * clamp(v * (1.0 / 6.0) + 0.5, 0.0, 1.0); }
        case 16u: { return select(p.alpha * expm1(v), v, v > 0.0); }
        case 17u: { return p.beta * select(p.alpha * expm1(v), v, v > 0.0); }
        case 18u: { return max(v, 0.0) + min(p.alpha * expm1(v / p.alpha), 0.0); }
        case 19u: { return softplus(v); }
        case 20u: { return v / (1.0 + abs(v)); }
        case 21u: { return v * tanh_pos(softplus(v)); }
        case 22u: { return log(v); }
        case 23u: { return 1.0 / v; }
        case 24u: { return floor(v); }
        case 25u: { return ceil(v); }
        case 26u: { return round(v); }
        case 27u: { return select(select(v, -1.0, v < 0.0), 1.0, v > 0.0); }
        case 28u: { return sin(v); }
        case 29u: { return cos(v); }
        case 30u: { return select(0.0, 1.0, v == 0.0); }
        case 31u: { return select(0.0, 1.0, v != 0.0); }
        default: { return v; }
    }
}

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    y[i] = apply(x[i]);
}

// The vec4 entry, for tensors of whole vec4s (the op checks numel % 4 == 0): the same function
// per component, with vec4 loads and stores and 4 vec4s per invocation (on lavapipe a storage
// access is a per-lane loop whatever its width). p.n counts vec4s here. Only this entry uses
// x4 / y4, only `main` uses x / y, so the shared binding slots never meet in one pipeline.
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y4: array<vec4<f32>>;

@compute @workgroup_size(16) fn main_v4(gid: Grid) {
    let i4 = (flat(gid, 16u)) * 4u;
    for (var k = 0u; k < 4u; k++) {
        if (i4 + k < p.n) {
            let v = x4[i4 + k];
            y4[i4 + k] = vec4<f32>(apply(v.x), apply(v.y), apply(v.z), apply(v.w));
        }
    }
}
