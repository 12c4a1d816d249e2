// TopK along one axis: the input viewed as (outer, len, inner), the outputs as (outer, k,
// inner). One invocation per input element ranks it in its row (how many elements come first:
// larger, or smaller when LARGEST is 0, or equal at a lower index: a stable order, so ties give
// the lower index first) and, when the rank is below k, writes its value (IDX 0) or its index
// (IDX 1, u32) at that rank. Deterministic: every output slot has exactly one writer.

override LARGEST: u32 = 1u;
override IDX: u32 = 0u;

#include "TopKParams"

@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<u32>;
@group(0) @binding(2) var<uniform> p: TopKParams;

fn element(i: u32) {
    let inner = i % p.inner;
    let t = i / p.inner;
    let e = t % p.len;
    let o = t / p.len;
    let base = o * p.len * p.inner + inner;
    let v = src[base + e * p.inner];
    var rank = 0u;
    for (var j = 0u; j < p.len; j++) {
        let w = src[base + j * p.inner];
        let first = select((w < v), (w > v), LARGEST == 1u) || (w == v && j < e);
        rank += u32(first);
    }
    if (rank < p.k) {
        let at = (o * p.k + rank) * p.inner + inner;
        dst[at] = select(bitcast<u32>(v), e, IDX == 1u);
    }
}

#include "common/elements.wgsl"
