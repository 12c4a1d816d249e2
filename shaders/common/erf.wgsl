// erf by Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), odd-extended, on the includer's
// `erf_t` (f32 in common/unary_fns.wgsl, the epilogue's act_t in common/epilogue.wgsl; a shader
// includes one of the two).
fn erf_approx(v: erf_t) -> erf_t {
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let r = 1.0 - poly * exp(-a * a);
    return select(r, -r, v < erf_t(0.0));
}
