// TokenAttention with vec4 loads and stores, for D % 4 == 0 and offsets and strides multiples of 4
// (every head slice starts on a vec4): on lavapipe a storage load costs a per-lane loop whatever its width, so one
// vec4 load instead of four scalar ones makes the key/value walk about 4x cheaper. Otherwise the
// same kernel as token_attention.wgsl (see there): one invocation per query, online softmax over
// the TK keys of its row block, no score matrix in memory, no barriers.
//
// q, k, v, out: strided views (common/token_attention.wgsl), every offset and stride a
// multiple of 4.

@group(0) @binding(0) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> out: array<vec4<f32>>;

// vec4 j of the head slice starting at vec4 `base` (offsets in vec4s).
fn load_q(base: u32, j: u32) -> vec4<f32> { return q[base + j]; }
fn load_k(base: u32, j: u32) -> vec4<f32> { return k[base + j]; }
fn load_v(base: u32, j: u32) -> vec4<f32> { return v[base + min(j, N4 - 1u)]; }

// Writes the query's output vec4s j0 .. j0 + CH - 1 (those below N4).
fn store_out(qoff: u32, j0: u32, inv: f32, a0: vec4<f32>, a1: vec4<f32>, a2: vec4<f32>,
             a3: vec4<f32>, a4: vec4<f32>, a5: vec4<f32>, a6: vec4<f32>, a7: vec4<f32>) {
    if (CH > 0u && j0 + 0u < N4) { out[qoff + j0 + 0u] = a0 * inv; }
    if (CH > 1u && j0 + 1u < N4) { out[qoff + j0 + 1u] = a1 * inv; }
    if (CH > 2u && j0 + 2u < N4) { out[qoff + j0 + 2u] = a2 * inv; }
    if (CH > 3u && j0 + 3u < N4) { out[qoff + j0 + 3u] = a3 * inv; }
    if (CH > 4u && j0 + 4u < N4) { out[qoff + j0 + 4u] = a4 * inv; }
    if (CH > 5u && j0 + 5u < N4) { out[qoff + j0 + 5u] = a5 * inv; }
    if (CH > 6u && j0 + 6u < N4) { out[qoff + j0 + 6u] = a6 * inv; }
    if (CH > 7u && j0 + 7u < N4) { out[qoff + j0 + 7u] = a7 * inv; }
}

// An element offset in this kernel's load unit.
fn at(offset: u32) -> u32 {
    return offset / 4u;
}

#include "common/token_attention.wgsl"
