// One step of an online softmax with one exp (attention, token_attention*): for the new score s,
// either it or the running maximum m is the new maximum. Updates m and the running sum l and
// returns (corr, e): the factor rescaling what was accumulated so far and the weight of s.
fn online_step(s: f32, m: ptr<function, f32>, l: ptr<function, f32>) -> vec2<f32> {
    let dm = s - *m;
    let ed = exp(-abs(dm));
    let corr = select(1.0, ed, dm > 0.0);
    let e = select(ed, 1.0, dm > 0.0);
    *l = *l * corr + e;
    *m = max(*m, s);
    return vec2<f32>(corr, e);
}
