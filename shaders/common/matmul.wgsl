// Shared by matmul.wgsl and matmul_v4.wgsl: the parameters, the C / residual bindings, the
// epilogue (alpha A B + beta C, then the fused tail) and the work mapping. The includer
// declares a, b and y.
alias act_t = f32;
#include "common/epilogue.wgsl"
override HAS_C: bool = false;
override WG: u32 = 64u;
// FLAT: one invocation per (batch, row block, column block), column blocks fastest, for narrow
// outputs (N/4 < WG) where the default mapping (a workgroup per row block) leaves lanes idle:
// batched attention products like [2048, 16, 16] x [16, 16] would use 4 of 64 lanes.
override FLAT: bool = false;

#include "MatmulParams"

@group(0) @binding(2) var<storage, read> c: array<f32>;
@group(0) @binding(3) var<storage, read> r: array<f32>;
@group(0) @binding(5) var<uniform> p: MatmulParams;

fn finish(v: f32, coff: u32, m: u32, n: u32, idx: u32) -> f32 {
    var o = p.gemm_alpha * v;
    if (HAS_C) { o += p.gemm_beta * c[coff + m * p.scm + n * p.scn]; }
    return epilogue(o, idx);
}

// One invocation's work: batch index, row and column block, and the batch offsets of A, B, C
// and y; `live` is false past the work.
struct Tile {
    live: bool,
    bi: u32,
    mblk: u32,
    nblk: u32,
    aoff: u32,
    boff: u32,
    coff: u32,
    yoff: u32,
}

// The tile of invocation `lid` of workgroup `g`.
fn tile(g: u32, lid: u32) -> Tile {
    var mblk: u32;
    var bi: u32;
    var nblk: u32;
    if (FLAT) {
        let t = g * WG + lid;
        if (t >= p.total) { return Tile(); }
        nblk = t % p.nb;
        mblk = (t / p.nb) % p.mb;
        bi = t / (p.nb * p.mb);
    } else {
        if (g >= p.total) { return Tile(); }
        let chunk = g % p.chunks;
        let t = g / p.chunks;
        mblk = t % p.mb;
        bi = t / p.mb;
        nblk = chunk * WG + lid;
        if (nblk >= p.nb) { return Tile(); }
    }
    // Batch offsets of A, B, C from the batch index.
    var aoff = 0u;
    var boff = 0u;
    var coff = 0u;
    var rem = bi;
    for (var d = i32(p.rank) - 1; d >= 0; d--) {
        let dim = p.shape[d / 4][d % 4];
        let ix = rem % dim;
        rem = rem / dim;
        aoff += ix * p.a_bs[d / 4][d % 4];
        boff += ix * p.b_bs[d / 4][d % 4];
        coff += ix * p.c_bs[d / 4][d % 4];
    }
    return Tile(true, bi, mblk, nblk, aoff, boff, coff, bi * p.m * p.n);
}
