// Fused windowed multi-head self-attention core (Swin-style windows), barrier-free: one
// workgroup per (batch, head, window, chunk of CH output dims), one invocation per query token
// of the window. Each invocation walks the window's keys once with an online softmax (running
// max, running sum, rescaled accumulator), so the score matrix never exists in memory. The key
// walk depends on the workgroup only, so key/value addresses are uniform across the workgroup
// and no branch in the loop diverges: lavapipe then loads each key once for all invocations
// instead of gathering per lane; the Swin mask is applied as a select, not a branch.
//
// Geometry: the map (H, W) is zero-padded to (Hp, Wp), multiples of the window WS, then rolled
// by (-sh, -sw) (torch.roll); windows tile the rolled map. A token at rolled (r, c) comes from
// original ((r + sh) mod Hp, (c + sw) mod Wp); tokens from the padding are excluded as keys and
// produce no output. With MASK = 1, keys whose Swin region label differs from the query's are
// excluded. Writing each result at the query's original position is the inverse roll and crop.
//
// q/k/v: [N, 3, heads, H*W, D4] (attention_proj.wgsl LAYOUT 1; D4 = D rounded up to a multiple
// of 4, the padding dims hold 0), read as vec4s. out: NCHW [N, heads*D, H*W].

override D: u32 = 32u;     // head dim
override N4: u32 = 8u;     // D4 / 4: vec4s per token
override QN: u32 = 8u;     // min(N4, 8): vec4s of q kept in registers
override CH: u32 = 8u;     // vec4s of output per workgroup, min(N4, 8)
override WS: u32 = 8u;     // window size; the workgroup has WS * WS invocations
override MASK: u32 = 0u;   // Swin shifted-window mask

#include "CoreParams"

#include "common/online_softmax.wgsl"
#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> qkv: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<uniform> p: CoreParams;

// Swin region of a rolled coordinate along one axis: [0, size - WS), [size - WS, size - s),
// [size - s, size); a single region when that axis is not shifted.
fn region(v: u32, size: u32, s: u32) -> u32 {
    if (s == 0u) { return 0u; }
    return select(select(2u, 1u, v < size - s), 0u, v < size - WS);
}

@compute @workgroup_size(WS * WS) fn main(gid: Grid) {
    let g = group(gid);
    if (g >= p.groups) { return; }
    let nwx = p.wp / WS;
    let nwin = (p.hp / WS) * nwx;
    let chunk = g % p.chunks;
    let t = g / p.chunks;
    let win = t % nwin;
    let nh = t / nwin;
    let head = nh % p.heads;
    let n = nh / p.heads;
    let r0 = (win / nwx) * WS;
    let c0 = (win % nwx) * WS;

    let rr = r0 + gid.lid / WS;
    let rc = c0 + gid.lid % WS;
    let qrow = (rr + p.sh) % p.hp;
    let qcol = (rc + p.sw) % p.wp;
    if (qrow >= p.h || qcol >= p.w) { return; }
    let tok = qrow * p.w + qcol;
    let label = region(rr, p.hp, p.sh) * 3u + region(rc, p.wp, p.sw);

    let hw = p.h * p.w;
    let plane = hw * N4;
    let qbase = ((n * 3u) * p.heads + head) * plane;
    let kbase = qbase + p.heads * plane;
    let vbase = kbase + p.heads * plane;
    let j0 = chunk * CH;

    // q (up to 32 dims) and the accumulators are named registers, not arrays: lavapipe keeps
    // private arrays in scratch memory. QN and CH are constants, so the unused ones vanish.
    let qoff = qbase + tok * N4;
    var q0 = vec4<f32>(0.0);
    var q1 = vec4<f32>(0.0);
    var q2 = vec4<f32>(0.0);
    var q3 = vec4<f32>(0.0);
    var q4 = vec4<f32>(0.0);
    var q5 = vec4<f32>(0.0);
    var q6 = vec4<f32>(0.0);
    var q7 = vec4<f32>(0.0);
    if (QN > 0u) { q0 = qkv[qoff + 0u] * p.scale; }
    if (QN > 1u) { q1 = qkv[qoff + 1u] * p.scale; }
    if (QN > 2u) { q2 = qkv[qoff + 2u] * p.scale; }
    if (QN > 3u) { q3 = qkv[qoff + 3u] * p.scale; }
    if (QN > 4u) { q4 = qkv[qoff + 4u] * p.scale; }
    if (QN > 5u) { q5 = qkv[qoff + 5u] * p.scale; }
    if (QN > 6u) { q6 = qkv[qoff + 6u] * p.scale; }
    if (QN > 7u) { q7 = qkv[qoff + 7u] * p.scale; }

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
    for (var kk = 0u; kk < WS * WS; kk++) {
        let kr = r0 + kk / WS; // WS is a constant: no division
        let kc = c0 + kk % WS;
        // (kr + sh) mod hp without a division (kr < hp, sh < hp): integer division is
        // scalarised per lane on lavapipe, and this loop is the hot path
        let orow = select(kr + p.sh, kr + p.sh - p.hp, kr + p.sh >= p.hp);
        let ocol = select(kc + p.sw, kc + p.sw - p.wp, kc + p.sw >= p.wp);
        if (orow >= p.h || ocol >= p.w) { continue; } // uniform: the same for the whole workgroup
        let ktok = orow * p.w + ocol;
        let koff = kbase + ktok * N4;
        var s4 = vec4<f32>(0.0);
        if (QN > 0u) { s4 += q0 * qkv[koff + 0u]; }
        if (QN > 1u) { s4 += q1 * qkv[koff + 1u]; }
        if (QN > 2u) { s4 += q2 * qkv[koff + 2u]; }
        if (QN > 3u) { s4 += q3 * qkv[koff + 3u]; }
        if (QN > 4u) { s4 += q4 * qkv[koff + 4u]; }
        if (QN > 5u) { s4 += q5 * qkv[koff + 5u]; }
        if (QN > 6u) { s4 += q6 * qkv[koff + 6u]; }
        if (QN > 7u) { s4 += q7 * qkv[koff + 7u]; }
        for (var j = QN; j < N4; j++) {
            s4 += qkv[qoff + j] * p.scale * qkv[koff + j];
        }
        var s = s4.x + s4.y + s4.z + s4.w;
        if (MASK == 1u) {
            let klabel = region(kr, p.hp, p.sh) * 3u + region(kc, p.wp, p.sw);
            s = select(s, -3.0e38, klabel != label); // exp(-3e38 - m) == 0 below
        }
        let ce = online_step(s, &m, &l);
        let corr = ce.x;
        let e = ce.y;
        let voff = vbase + ktok * N4 + j0;
        if (CH > 0u) { a0 = a0 * corr + e * qkv[voff + min(0u, N4 - 1u - j0)]; }
        if (CH > 1u) { a1 = a1 * corr + e * qkv[voff + min(1u, N4 - 1u - j0)]; }
        if (CH > 2u) { a2 = a2 * corr + e * qkv[voff + min(2u, N4 - 1u - j0)]; }
        if (CH > 3u) { a3 = a3 * corr + e * qkv[voff + min(3u, N4 - 1u - j0)]; }
        if (CH > 4u) { a4 = a4 * corr + e * qkv[voff + min(4u, N4 - 1u - j0)]; }
        if (CH > 5u) { a5 = a5 * corr + e * qkv[voff + min(5u, N4 - 1u - j0)]; }
        if (CH > 6u) { a6 = a6 * corr + e * qkv[voff + min(6u, N4 - 1u - j0)]; }
        if (CH > 7u) { a7 = a7 * corr + e * qkv[voff + min(7u, N4 - 1u - j0)]; }
    }
    let inv = 1.0 / l;
    let obase = (n * p.heads * D + head * D + j0 * 4u) * hw + tok;
    var acc = array<vec4<f32>, 8>(a0, a1, a2, a3, a4, a5, a6, a7);
    for (var j = 0u; j < CH; j++) {
        for (var e = 0u; e < 4u; e++) {
            if (j0 * 4u + j * 4u + e < D) {
                out[obase + (j * 4u + e) * hw] = acc[j][e] * inv;
            }
        }
    }
}
