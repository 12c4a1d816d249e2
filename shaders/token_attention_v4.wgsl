// TokenAttention with vec4 loads and stores, for D % 4 == 0 and C % 4 == 0 (every head slice
// starts on a vec4): on lavapipe a storage load costs a per-lane loop whatever its width, so one
// vec4 load instead of four scalar ones makes the key/value walk about 4x cheaper. Otherwise the
// same kernel as token_attention.wgsl (see there): one invocation per query, online softmax over
// the TK keys of its row block, no score matrix in memory, no barriers.
//
// q, out: [n, T, C] and k, v: [n, TK, C] token-major, C = heads * D; head h owns channels
// h D .. (h + 1) D.

override D: u32 = 16u;   // head dim
override N4: u32 = 4u;   // ceil(D / 4)
override QN: u32 = 4u;   // min(N4, 8): vec4s of q kept in named registers
override CH: u32 = 4u;   // min(N4, 8): output vec4s per workgroup
override WG: u32 = 16u;  // queries per workgroup

struct Params {
    n: u32,
    t: u32,
    c: u32,
    heads: u32,
    chunks: u32,
    qblocks: u32,
    groups: u32,
    scale: f32,
    tk: u32,
}

@group(0) @binding(0) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> out: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> p: Params;

// vec4 j of the head slice starting at vec4 `base` (offsets in vec4s).
fn load_q(base: u32, j: u32) -> vec4<f32> { return q[base + j]; }
fn load_k(base: u32, j: u32) -> vec4<f32> { return k[base + j]; }
fn load_v(base: u32, j: u32) -> vec4<f32> { return v[base + min(j, N4 - 1u)]; }

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let g = wid.x + wid.y * nwg.x;
    if (g >= p.groups) { return; }
    let qb = g % p.qblocks;
    let r = g / p.qblocks;
    let chunk = r % p.chunks;
    let r2 = r / p.chunks;
    let head = r2 % p.heads;
    let n = r2 / p.heads;
    let i = qb * WG + lid;
    if (i >= p.t) { return; }
    let row0 = n * p.t;
    let krow0 = n * p.tk;
    let hoff = head * D;
    let qoff = ((row0 + i) * p.c + hoff) / 4u;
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
        let koff = ((krow0 + kk) * p.c + hoff) / 4u;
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
        let s = (s4.x + s4.y + s4.z + s4.w) * p.scale;
        // online softmax with one exp: either the new score or the old maximum is the max
        let dm = s - m;
        let ed = exp(-abs(dm));
        let corr = select(1.0, ed, dm > 0.0);
        let e = select(ed, 1.0, dm > 0.0);
        l = l * corr + e;
        m = max(m, s);
        if (CH > 0u) { a0 = a0 * corr + e * load_v(koff, j0 + 0u); }
        if (CH > 1u) { a1 = a1 * corr + e * load_v(koff, j0 + 1u); }
        if (CH > 2u) { a2 = a2 * corr + e * load_v(koff, j0 + 2u); }
        if (CH > 3u) { a3 = a3 * corr + e * load_v(koff, j0 + 3u); }
        if (CH > 4u) { a4 = a4 * corr + e * load_v(koff, j0 + 4u); }
        if (CH > 5u) { a5 = a5 * corr + e * load_v(koff, j0 + 5u); }
        if (CH > 6u) { a6 = a6 * corr + e * load_v(koff, j0 + 6u); }
        if (CH > 7u) { a7 = a7 * corr + e * load_v(koff, j0 + 7u); }
    }
    let inv = 1.0 / l;
    if (CH > 0u && j0 + 0u < N4) { out[qoff + j0 + 0u] = a0 * inv; }
    if (CH > 1u && j0 + 1u < N4) { out[qoff + j0 + 1u] = a1 * inv; }
    if (CH > 2u && j0 + 2u < N4) { out[qoff + j0 + 2u] = a2 * inv; }
    if (CH > 3u && j0 + 3u < N4) { out[qoff + j0 + 3u] = a3 * inv; }
    if (CH > 4u && j0 + 4u < N4) { out[qoff + j0 + 4u] = a4 * inv; }
    if (CH > 5u && j0 + 5u < N4) { out[qoff + j0 + 5u] = a5 * inv; }
    if (CH > 6u && j0 + 6u < N4) { out[qoff + j0 + 6u] = a6 * inv; }
    if (CH > 7u && j0 + 7u < N4) { out[qoff + j0 + 7u] = a7 * inv; }
}
