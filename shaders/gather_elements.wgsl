// GatherElements along one axis with constant indices (pre-normalized, u32): the output has
// the indices' shape; out[i] = src[i with its axis coordinate replaced by idx[i]].

#include "GatherElementsParams"

@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read> idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(3) var<uniform> p: GatherElementsParams;

fn element(i: u32) {
    var rem = i;
    var s = 0u;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let size = p.shape[k / 4][k % 4];
        let c = select(rem % size, idx[i], u32(k) == p.axis);
        rem = rem / size;
        s = s + c * p.src_strides[k / 4][k % 4];
    }
    dst[i] = src[s];
}

#include "common/elements.wgsl"
