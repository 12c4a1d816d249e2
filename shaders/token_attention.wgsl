// Multi-head attention over token rows, barrier-free: one workgroup per (row block n, head,
// chunk of 8 output vec4s, block of WG queries), one invocation per query. Each invocation walks
// the TK keys of its row block once with an online softmax (running max, running sum, rescaled
// accumulator), so the [T, T] score matrix never exists in memory. Key and value addresses
// depend on the workgroup only, so their loads are uniform across it.
//
// q, k, v, out: strided views, T queries and TK keys (TK < T where keys come from a reduced
// sequence) per lead index (row block, head), head dim D contiguous.
// Scalars are gathered into vec4s (dims past D read 0), so any D and C work.

@group(0) @binding(0) var<storage, read> q: array<f32>;
@group(0) @binding(1) var<storage, read> k: array<f32>;
@group(0) @binding(2) var<storage, read> v: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

// Dims 4 j .. 4 j + 3 of the head slice starting at `base`; dims at or past D read 0.
fn load_q(base: u32, j: u32) -> vec4<f32> {
    let d = j * 4u;
    return vec4<f32>(
        select(0.0, q[base + min(d, D - 1u)], d < D),
        select(0.0, q[base + min(d + 1u, D - 1u)], d + 1u < D),
        select(0.0, q[base + min(d + 2u, D - 1u)], d + 2u < D),
        select(0.0, q[base + min(d + 3u, D - 1u)], d + 3u < D));
}
fn load_k(base: u32, j: u32) -> vec4<f32> {
    let d = j * 4u;
    return vec4<f32>(
        select(0.0, k[base + min(d, D - 1u)], d < D),
        select(0.0, k[base + min(d + 1u, D - 1u)], d + 1u < D),
        select(0.0, k[base + min(d + 2u, D - 1u)], d + 2u < D),
        select(0.0, k[base + min(d + 3u, D - 1u)], d + 3u < D));
}
fn load_v(base: u32, j: u32) -> vec4<f32> {
    let d = min(j, N4 - 1u) * 4u;
    return vec4<f32>(
        select(0.0, v[base + min(d, D - 1u)], d < D),
        select(0.0, v[base + min(d + 1u, D - 1u)], d + 1u < D),
        select(0.0, v[base + min(d + 2u, D - 1u)], d + 2u < D),
        select(0.0, v[base + min(d + 3u, D - 1u)], d + 3u < D));
}

// Writes dims 4 (j0 + j) .. + 3 of the query's head slice (those below D).
fn store_out(qoff: u32, j0: u32, inv: f32, a0: vec4<f32>, a1: vec4<f32>, a2: vec4<f32>,
             a3: vec4<f32>, a4: vec4<f32>, a5: vec4<f32>, a6: vec4<f32>, a7: vec4<f32>) {
    var acc = array<vec4<f32>, 8>(a0, a1, a2, a3, a4, a5, a6, a7);
    for (var j = 0u; j < CH; j++) {
        for (var e = 0u; e < 4u; e++) {
            let dim = (j0 + j) * 4u + e;
            if (dim < D) {
                out[qoff + dim] = acc[j][e] * inv;
            }
        }
    }
}

// An element offset in this kernel's load unit.
fn at(offset: u32) -> u32 {
    return offset;
}

#include "common/token_attention.wgsl"
