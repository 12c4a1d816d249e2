// MatMul with vec4 loads, for row-major A [.., M, K] and B [.., K, N] with K % 4 == 0 and
// N % 4 == 0 (every row starts on a vec4): each invocation computes 4 rows x 4 columns and per
// 4 k loads 4 vec4s of A (one per row, along k) and 4 of B (one per k, along n) for 64 FMAs,
// where matmul.wgsl loads 32 scalars. On lavapipe a storage load costs a per-lane loop whatever
// its width, so this is ~4x fewer load instructions. WIDE (M >= 8, N % 8 == 0): 8 rows x 8
// columns per invocation, 16 vec4 loads per 4 k for 256 FMAs. Same mapping, epilogue and
// parameters as matmul.wgsl (see there; mb, nb count blocks of this kernel's size); the strides
// sak = sbn = 1 are implied.

override WIDE: bool = false;
#include "common/matmul.wgsl"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> y: array<vec4<f32>>;

fn store_row(row: vec4<f32>, coff: u32, m: u32, n0: u32, yoff: u32) {
    if (m >= p.m) { return; }
    let base = yoff + m * p.n + n0;
    y[base / 4u] = vec4<f32>(finish(row.x, coff, m, n0, base), finish(row.y, coff, m, n0 + 1u, base + 1u),
                             finish(row.z, coff, m, n0 + 2u, base + 2u), finish(row.w, coff, m, n0 + 3u, base + 3u));
}

// A[m, k .. k + 3] (vec4 index from element offsets), rows past M reading 0.
fn lda4(aoff: u32, m: u32, kk: u32) -> vec4<f32> {
    return select(vec4<f32>(0.0), a[(aoff + min(m, p.m - 1u) * p.sam + kk) / 4u], m < p.m);
}

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let t = tile(group(gid), gid.lid);
    if (!t.live) { return; }
    let bs = select(4u, 8u, WIDE);
    let m0 = t.mblk * bs;
    let n0 = t.nblk * bs;
    var c0 = vec4<f32>(0.0);
    var c1 = vec4<f32>(0.0);
    var c2 = vec4<f32>(0.0);
    var c3 = vec4<f32>(0.0);
    var c4 = vec4<f32>(0.0);
    var c5 = vec4<f32>(0.0);
    var c6 = vec4<f32>(0.0);
    var c7 = vec4<f32>(0.0);
    var d0 = vec4<f32>(0.0);
    var d1 = vec4<f32>(0.0);
    var d2 = vec4<f32>(0.0);
    var d3 = vec4<f32>(0.0);
    var d4 = vec4<f32>(0.0);
    var d5 = vec4<f32>(0.0);
    var d6 = vec4<f32>(0.0);
    var d7 = vec4<f32>(0.0);
    for (var kk = 0u; kk < p.k; kk += 4u) {
        let bb = (t.boff + kk * p.sbk + n0) / 4u;
        let s4 = p.sbk / 4u;
        let b0 = b[bb];
        let b1 = b[bb + s4];
        let b2 = b[bb + 2u * s4];
        let b3 = b[bb + 3u * s4];
        let a0 = lda4(t.aoff, m0, kk);
        let a1 = lda4(t.aoff, m0 + 1u, kk);
        let a2 = lda4(t.aoff, m0 + 2u, kk);
        let a3 = lda4(t.aoff, m0 + 3u, kk);
        c0 += a0.x * b0 + a0.y * b1 + a0.z * b2 + a0.w * b3;
        c1 += a1.x * b0 + a1.y * b1 + a1.z * b2 + a1.w * b3;
        c2 += a2.x * b0 + a2.y * b1 + a2.z * b2 + a2.w * b3;
        c3 += a3.x * b0 + a3.y * b1 + a3.z * b2 + a3.w * b3;
        if (WIDE) {
            let e0 = b[bb + 1u];
            let e1 = b[bb + s4 + 1u];
            let e2 = b[bb + 2u * s4 + 1u];
            let e3 = b[bb + 3u * s4 + 1u];
            let a4 = lda4(t.aoff, m0 + 4u, kk);
            let a5 = lda4(t.aoff, m0 + 5u, kk);
            let a6 = lda4(t.aoff, m0 + 6u, kk);
            let a7 = lda4(t.aoff, m0 + 7u, kk);
            c4 += a4.x * b0 + a4.y * b1 + a4.z * b2 + a4.w * b3;
            c5 += a5.x * b0 + a5.y * b1 + a5.z * b2 + a5.w * b3;
            c6 += a6.x * b0 + a6.y * b1 + a6.z * b2 + a6.w * b3;
            c7 += a7.x * b0 + a7.y * b1 + a7.z * b2 + a7.w * b3;
            d0 += a0.x * e0 + a0.y * e1 + a0.z * e2 + a0.w * e3;
            d1 += a1.x * e0 + a1.y * e1 + a1.z * e2 + a1.w * e3;
            d2 += a2.x * e0 + a2.y * e1 + a2.z * e2 + a2.w * e3;
            d3 += a3.x * e0 + a3.y * e1 + a3.z * e2 + a3.w * e3;
            d4 += a4.x * e0 + a4.y * e1 + a4.z * e2 + a4.w * e3;
            d5 += a5.x * e0 + a5.y * e1 + a5.z * e2 + a5.w * e3;
            d6 += a6.x * e0 + a6.y * e1 + a6.z * e2 + a6.w * e3;
            d7 += a7.x * e0 + a7.y * e1 + a7.z * e2 + a7.w * e3;
        }
    }
    store_row(c0, t.coff, m0, n0, t.yoff);
    store_row(c1, t.coff, m0 + 1u, n0, t.yoff);
    store_row(c2, t.coff, m0 + 2u, n0, t.yoff);
    store_row(c3, t.coff, m0 + 3u, n0, t.yoff);
    if (WIDE) {
        store_row(c4, t.coff, m0 + 4u, n0, t.yoff);
        store_row(c5, t.coff, m0 + 5u, n0, t.yoff);
        store_row(c6, t.coff, m0 + 6u, n0, t.yoff);
        store_row(c7, t.coff, m0 + 7u, n0, t.yoff);
        store_row(d0, t.coff, m0, n0 + 4u, t.yoff);
        store_row(d1, t.coff, m0 + 1u, n0 + 4u, t.yoff);
        store_row(d2, t.coff, m0 + 2u, n0 + 4u, t.yoff);
        store_row(d3, t.coff, m0 + 3u, n0 + 4u, t.yoff);
        store_row(d4, t.coff, m0 + 4u, n0 + 4u, t.yoff);
        store_row(d5, t.coff, m0 + 5u, n0 + 4u, t.yoff);
        store_row(d6, t.coff, m0 + 6u, n0 + 4u, t.yoff);
        store_row(d7, t.coff, m0 + 7u, n0 + 4u, t.yoff);
    }
}
