// Batched matrix multiply with a fused epilogue, for ONNX MatMul and Gemm:
//   y[b, m, n] = epilogue(alpha * sum_k A[b, m, k] * B[b, k, n] + beta * C[b, m, n])
// A, B and C are read through element strides (transposes and numpy broadcasting of the batch
// dimensions are strides; C broadcast dimensions have stride 0); y is contiguous [batch, M, N].
// Register tiling: each invocation computes 4 rows x 4 columns (16 accumulators). The row block
// comes from the workgroup id, so the 4 A loads per k are uniform across the workgroup; the
// column block from the local id. No workgroup memory, no barriers (lavapipe).

#include "common/matmul.wgsl"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

fn store_row(row: vec4<f32>, coff: u32, m: u32, n0: u32, yoff: u32) {
    if (m >= p.m) { return; }
    let base = yoff + m * p.n + n0;
    if (n0 < p.n) { y[base] = finish(row.x, coff, m, n0, base); }
    if (n0 + 1u < p.n) { y[base + 1u] = finish(row.y, coff, m, n0 + 1u, base + 1u); }
    if (n0 + 2u < p.n) { y[base + 2u] = finish(row.z, coff, m, n0 + 2u, base + 2u); }
    if (n0 + 3u < p.n) { y[base + 3u] = finish(row.w, coff, m, n0 + 3u, base + 3u); }
}

// B[k, n] with columns past N (and their clamped addresses) reading 0.
fn ldb(boff: u32, kk: u32, n: u32) -> f32 {
    return select(0.0, b[boff + kk * p.sbk + min(n, p.n - 1u) * p.sbn], n < p.n);
}
fn lda(aoff: u32, m: u32, kk: u32) -> f32 {
    return select(0.0, a[aoff + min(m, p.m - 1u) * p.sam + kk * p.sak], m < p.m);
}

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let t = tile(group(gid), gid.lid);
    if (!t.live) { return; }
    let m0 = t.mblk * 4u;
    let n0 = t.nblk * 4u;
    var c0 = vec4<f32>(0.0);
    var c1 = vec4<f32>(0.0);
    var c2 = vec4<f32>(0.0);
    var c3 = vec4<f32>(0.0);
    for (var kk = 0u; kk < p.k; kk++) {
        let bv = vec4<f32>(ldb(t.boff, kk, n0), ldb(t.boff, kk, n0 + 1u), ldb(t.boff, kk, n0 + 2u), ldb(t.boff, kk, n0 + 3u));
        c0 += lda(t.aoff, m0, kk) * bv;
        c1 += lda(t.aoff, m0 + 1u, kk) * bv;
        c2 += lda(t.aoff, m0 + 2u, kk) * bv;
        c3 += lda(t.aoff, m0 + 3u, kk) * bv;
    }
    store_row(c0, t.coff, m0, n0, t.yoff);
    store_row(c1, t.coff, m0 + 1u, n0, t.yoff);
    store_row(c2, t.coff, m0 + 2u, n0, t.yoff);
    store_row(c3, t.coff, m0 + 3u, n0, t.yoff);
}
