// The fused tail of conv, conv-transpose and matmul (ops/conv.rs `Epilogue`; its CPU twin is
// `Epilogue::apply`): residual add before or after the activation. The includer declares the
// element type (`alias act_t = f32;` or `vec4<f32>`), the residual binding `r: array<act_t>`
// (read only when RES != 0) and a uniform `p` whose `alpha`, `beta` are the activation's.
// ACT: 0 none, 1 relu, 2 leaky relu (alpha), 3 clip (alpha, beta), 4 sigmoid, 5 tanh,
// 6 hard sigmoid (alpha, beta), 7 hard swish, 8 silu (v * sigmoid(v)), 9 gelu (erf), 10 gelu
// (tanh approximation); the codes are `Epilogue::codes`', the formulas those of
// common/unary_fns.wgsl, written for act_t.
override ACT: u32 = 0u;
override RES: u32 = 0u; // 0 none, 1 add residual before the activation, 2 after it
alias erf_t = act_t;
#include "common/erf.wgsl"

// The activation `code` (ACT's codes) of v; `act` is it with ACT.
fn act_of(code: u32, v: act_t) -> act_t {
    switch code {
        case 1u: { return max(v, act_t(0.0)); }
        case 2u: { return select(v * p.alpha, v, v >= act_t(0.0)); }
        case 3u: { return clamp(v, act_t(p.alpha), act_t(p.beta)); }
        case 4u: { return act_t(1.0) / (act_t(1.0) + exp(-v)); }
        case 5u: { return tanh(v); }
        case 6u: { return clamp(v * p.alpha + act_t(p.beta), act_t(0.0), act_t(1.0)); }
        case 7u: { return v * clamp(v * (1.0 / 6.0) + act_t(0.5), act_t(0.0), act_t(1.0)); }
        case 8u: { return v / (act_t(1.0) + exp(-v)); }
        case 9u: { return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752)); }
        case 10u: { return 0.5 * v * (1.0 + tanh(0.7978845608028654 * (v + 0.044715 * v * v * v))); }
        default: { return v; }
    }
}

fn act(v: act_t) -> act_t {
    return act_of(ACT, v);
}

// v with the residual r[i] (mode `res`, RES's codes) and the activation `code` applied (a
// kernel may take `res` from its uniform block: matmul_ub*, one pipeline for every mode).
fn epilogue_of(v: act_t, i: u32, code: u32, res: u32) -> act_t {
    var o = v;
    if (res == 1u) { o += r[i]; }
    o = act_of(code, o);
    if (res == 2u) { o += r[i]; }
    return o;
}

// v with the residual r[i] and the activation applied (ACT, RES).
fn epilogue(v: act_t, i: u32) -> act_t {
    return epilogue_of(v, i, ACT, RES);
}
