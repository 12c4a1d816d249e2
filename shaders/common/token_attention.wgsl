// The TokenAttention kernel shared by token_attention.wgsl (scalar loads, any D and C) and
// token_attention_v4.wgsl (vec4 loads, D % 4 == 0, C % 4 == 0): one workgroup per (row block n,
// head, chunk of CH output vec4s, block of WG queries), one invocation per query, an online
// softmax over the TK keys. The includer declares the q, k, v, out bindings and `at(offset)`
// (an element offset in its load unit), `load_q` / `load_k` / `load_v` (vec4 j of a head
// slice) and `store_out` (the CH output vec4s, already scaled by 1 / l).
//
// Each operand is a strided view (p.q, p.k, p.v, p.o = offset, lead-0 stride, lead-1 stride,
// token stride, in elements; the head dim contiguous), so packed qkv projections and transposed
// outputs need no copies. With p.bp > 0 the score of (lead index l, query i, key j) gets
// bias[((l % bp) T + i) TK + j] added after the scale.
override D: u32 = 16u;   // head dim
override N4: u32 = 4u;   // ceil(D / 4)
override QN: u32 = 4u;   // min(N4, 8): vec4s of q kept in named registers
override CH: u32 = 4u;   // min(N4, 8): output vec4s per workgroup
override WG: u32 = 16u;  // queries per workgroup

#include "TokenAttentionParams"
#include "common/online_softmax.wgsl"
#include "common/grid.wgsl"
@group(0) @binding(4) var<storage, read> bias: array<f32>;
@group(0) @binding(5) var<uniform> p: TokenAttentionParams;

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let g = group(gid);
    if (g >= p.groups) { return; }
    let qb = g % p.qblocks;
    let r = g / p.qblocks;
    let chunk = r % p.chunks;
    let lead = r / p.chunks;
    let h = lead % p.nh;
    let b = lead / p.nh;
    let i = qb * WG + gid.lid;
    if (i >= p.t) { return; }
    let qoff = at(p.q.x + b * p.q.y + h * p.q.z + i * p.q.w);
    let ooff = at(p.o.x + b * p.o.y + h * p.o.z + i * p.o.w);
    let kbase = p.k.x + b * p.k.y + h * p.k.z;
    let vbase = p.v.x + b * p.v.y + h * p.v.z;
    let boff = ((lead % max(p.bp, 1u)) * p.t + i) * p.tk;
    let j0 = chunk * CH;

    // q and the accumulators are named registers, not arrays: lavapipe keeps private arrays in
    // scratch memory. QN and CH are constants, so the unused ones vanish.
    var q0 = vec4<f32>(0.0);
    var q1 = vec4<f32>(0.0);
    var q2 = vec4<f32>(0.0);
    var q3 = vec4<f32>(0.0);
    var q4 = vec4<f32>(0.0);
    var q5 = vec4<f32>(0.0);
    var q6 = vec4<f32>(0.0);
    var q7 = vec4<f32>(0.0);
    if (QN > 0u) { q0 = load_q(qoff, 0u); }
    if (QN > 1u) { q1 = load_q(qoff, 1u); }
    if (QN > 2u) { q2 = load_q(qoff, 2u); }
    if (QN > 3u) { q3 = load_q(qoff, 3u); }
    if (QN > 4u) { q4 = load_q(qoff, 4u); }
    if (QN > 5u) { q5 = load_q(qoff, 5u); }
    if (QN > 6u) { q6 = load_q(qoff, 6u); }
    if (QN > 7u) { q7 = load_q(qoff, 7u); }

    var m = -1.0e30;
    var l = 0.0;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    var a4 = vec4<f32>(0.0);
    var a5 = vec4<f32>(0.0);
    var a6 = vec4<f32>(0.0);
    var a7 = vec4<f32>(0.0);
    for (var kk = 0u; kk < p.tk; kk++) {
        let koff = at(kbase + kk * p.k.w);
        let voff = at(vbase + kk * p.v.w);
        var s4 = vec4<f32>(0.0);
        if (QN > 0u) { s4 += q0 * load_k(koff, 0u); }
        if (QN > 1u) { s4 += q1 * load_k(koff, 1u); }
        if (QN > 2u) { s4 += q2 * load_k(koff, 2u); }
        if (QN > 3u) { s4 += q3 * load_k(koff, 3u); }
        if (QN > 4u) { s4 += q4 * load_k(koff, 4u); }
        if (QN > 5u) { s4 += q5 * load_k(koff, 5u); }
        if (QN > 6u) { s4 += q6 * load_k(koff, 6u); }
        if (QN > 7u) { s4 += q7 * load_k(koff, 7u); }
        for (var j = QN; j < N4; j++) {
            s4 += load_q(qoff, j) * load_k(koff, j);
        }
        // the graph scales the product (MatMul -> Mul), so scale after the dot
        var s = (s4.x + s4.y + s4.z + s4.w) * p.scale;
        if (p.bp > 0u) { s += bias[boff + kk]; }
        let ce = online_step(s, &m, &l);
        let corr = ce.x;
        let e = ce.y;
        if (CH > 0u) { a0 = a0 * corr + e * load_v(voff, j0 + 0u); }
        if (CH > 1u) { a1 = a1 * corr + e * load_v(voff, j0 + 1u); }
        if (CH > 2u) { a2 = a2 * corr + e * load_v(voff, j0 + 2u); }
        if (CH > 3u) { a3 = a3 * corr + e * load_v(voff, j0 + 3u); }
        if (CH > 4u) { a4 = a4 * corr + e * load_v(voff, j0 + 4u); }
        if (CH > 5u) { a5 = a5 * corr + e * load_v(voff, j0 + 5u); }
        if (CH > 6u) { a6 = a6 * corr + e * load_v(voff, j0 + 6u); }
        if (CH > 7u) { a7 = a7 * corr + e * load_v(voff, j0 + 7u); }
    }
    let inv = 1.0 / l;
    store_out(ooff, j0, inv, a0, a1, a2, a3, a4, a5, a6, a7);
}
