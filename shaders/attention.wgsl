// Fused windowed multi-head self-attention core (Swin-style windows), barrier-free: one
// invocation per (batch, head, query token, chunk of CH output dims). It walks the keys of its
// window once with an online softmax (running max, running sum, rescaled accumulator), so the
// score matrix never exists in memory.
//
// Geometry: the map (H, W) is zero-padded to (Hp, Wp), multiples of the window WS, then rolled
// by (-sh, -sw) (torch.roll); windows tile the rolled map. A query at original (r, c) sits at
// rolled ((r - sh) mod Hp, (c - sw) mod Wp); a key at rolled (kr, kc) comes from original
// ((kr + sh) mod Hp, (kc + sw) mod Wp). Keys from the padding are excluded; with MASK = 1 keys
// whose Swin region label differs from the query's are excluded too. Writing the result at
// the query's original position is the inverse roll and the crop.
//
// q/k/v: [N, 3, heads, H*W, D] (attention_proj.wgsl LAYOUT 1). out: NCHW [N, heads*D, H*W].

override D: u32 = 32u;     // head dim
override QD: u32 = 32u;    // min(D, 64): dims of q kept in registers
override CH: u32 = 32u;    // output dims per invocation, min(D, 32)
override WS: u32 = 8u;     // window size
override MASK: u32 = 0u;   // Swin shifted-window mask

struct Params {
    n: u32,
    heads: u32,
    h: u32,
    w: u32,
    hp: u32,
    wp: u32,
    sh: u32,
    sw: u32,
    chunks: u32,
    scale: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

// Swin region of a rolled coordinate along one axis: [0, size - WS), [size - WS, size - s),
// [size - s, size); a single region when that axis is not shifted.
fn region(v: u32, size: u32, s: u32) -> u32 {
    if (s == 0u) { return 0u; }
    if (v < size - WS) { return 0u; }
    if (v < size - s) { return 1u; }
    return 2u;
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid;
    let hw = p.h * p.w;
    let total = p.n * p.heads * hw * p.chunks;
    if (i >= total) { return; }
    // chunk fastest, then token: neighbouring invocations share a window and its keys
    let chunk = i % p.chunks;
    let t = i / p.chunks;
    let tok = t % hw;
    let nh = t / hw;
    let head = nh % p.heads;
    let n = nh / p.heads;
    let r = tok / p.w;
    let c = tok - r * p.w;
    let rr = (r + p.hp - p.sh) % p.hp;
    let rc = (c + p.wp - p.sw) % p.wp;
    let wr0 = (rr / WS) * WS;
    let wc0 = (rc / WS) * WS;
    let label = region(rr, p.hp, p.sh) * 3u + region(rc, p.wp, p.sw);

    let plane = hw * D;
    let qbase = ((n * 3u) * p.heads + head) * plane;
    let kbase = qbase + p.heads * plane;
    let vbase = kbase + p.heads * plane;
    let j0 = chunk * CH;

    var qv: array<f32, 64>;
    let qoff = qbase + tok * D;
    for (var j = 0u; j < QD; j++) {
        qv[j] = qkv[qoff + j] * p.scale;
    }

    var m = -3.0e38;
    var l = 0.0;
    var acc: array<f32, 32>;
    for (var j = 0u; j < CH; j++) {
        acc[j] = 0.0;
    }
    for (var kk = 0u; kk < WS * WS; kk++) {
        let kr = wr0 + kk / WS;
        let kc = wc0 + kk % WS;
        let orow = (kr + p.sh) % p.hp;
        let ocol = (kc + p.sw) % p.wp;
        if (orow >= p.h || ocol >= p.w) { continue; }
        if (MASK == 1u && region(kr, p.hp, p.sh) * 3u + region(kc, p.wp, p.sw) != label) { continue; }
        let ktok = orow * p.w + ocol;
        let koff = kbase + ktok * D;
        var s = 0.0;
        for (var j = 0u; j < QD; j++) {
            s += qv[j] * qkv[koff + j];
        }
        for (var j = QD; j < D; j++) {
            s += qkv[qoff + j] * p.scale * qkv[koff + j];
        }
        let m_new = max(m, s);
        let corr = exp(m - m_new);
        let e = exp(s - m_new);
        l = l * corr + e;
        m = m_new;
        let voff = vbase + ktok * D + j0;
        for (var j = 0u; j < CH; j++) {
            if (j0 + j < D) {
                acc[j] = acc[j] * corr + e * qkv[voff + j];
            }
        }
    }
    let inv = 1.0 / l;
    let obase = (n * p.heads * D + head * D + j0) * hw + tok;
    for (var j = 0u; j < CH; j++) {
        if (j0 + j < D) {
            out[obase + j * hw] = acc[j] * inv;
        }
    }
}
