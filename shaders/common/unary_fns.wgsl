// The scalar unary functions, by the op codes of `ops::elementwise::Unary` (its `code()`):
// shared by unary.wgsl (OP an override constant) and the generated fused elementwise kernels
// (ops/fused_elementwise.rs: the code a literal), so each call folds to its one case.
// 0 relu, 1 leaky_relu(alpha), 2 clip(lo, hi), 3 sigmoid, 4 tanh, 5 erf, 6 gelu (erf),
// 7 gelu (tanh approximation), 8 sqrt, 9 neg, 10 exp, 11 abs, 12 copy, 13 affine (alpha*x+beta),
// 14 hard_sigmoid(alpha, beta), 15 hard_swish, 16 elu(alpha), 17 selu(alpha, gamma),
// 18 celu(alpha), 19 softplus, 20 softsign, 21 mish, 22 log, 23 reciprocal, 24 floor, 25 ceil,
// 26 round (half to even), 27 sign, 28 sin, 29 cos; bools as 0.0 / 1.0: 30 not (of a bool),
// 31 to-bool (nonzero is true: Cast to bool); 32 silu (x * sigmoid(x)).

alias erf_t = f32;
#include "common/erf.wgsl"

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

fn unary_fn(op: u32, v: f32, alpha: f32, beta: f32) -> f32 {
    switch op {
        case 0u: { return max(v, 0.0); }
        case 1u: { return select(v * alpha, v, v >= 0.0); }
        case 2u: { return clamp(v, alpha, beta); }
        case 3u: { return 1.0 / (1.0 + exp(-v)); }
        case 4u: { return tanh(v); }
        case 5u: { return erf_approx(v); }
        case 6u: { return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752)); }
        case 7u: { return 0.5 * v * (1.0 + tanh(0.7978845608028654 * (v + 0.044715 * v * v * v))); }
        case 8u: { return sqrt(v); }
        case 9u: { return -v; }
        case 10u: { return exp(v); }
        case 11u: { return abs(v); }
        case 13u: { return alpha * v + beta; }
        case 14u: { return clamp(alpha * v + beta, 0.0, 1.0); }
        case 15u: { return v * clamp(v * (1.0 / 6.0) + 0.5, 0.0, 1.0); }
        case 16u: { return select(alpha * expm1(v), v, v > 0.0); }
        case 17u: { return beta * select(alpha * expm1(v), v, v > 0.0); }
        case 18u: { return max(v, 0.0) + min(alpha * expm1(v / alpha), 0.0); }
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
        case 32u: { return v / (1.0 + exp(-v)); }
        default: { return v; }
    }
}
