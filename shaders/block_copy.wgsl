// Block copy (Concat, contiguous slices): `outer` blocks of `chunk` contiguous elements,
// block o read at src_base + o * src_stride and written at dst_base + o * dst_stride.
#include "BlockParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<uniform> p: BlockParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    let o = i / p.chunk;
    let j = i - o * p.chunk;
    dst[p.dst_base + o * p.dst_stride + j] = src[p.src_base + o * p.src_stride + j];
}

// The vec4 entry (chunk, bases and strides multiples of 4): p.n, chunk, the strides and bases
// count vec4s; 4 vec4s per invocation. Only this entry uses src4 / dst4.
@group(0) @binding(0) var<storage, read> src4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> dst4: array<vec4<f32>>;

@compute @workgroup_size(64) fn main_v4(gid: Grid) {
    let i0 = flat(gid, 64u) * 4u;
    for (var i = i0; i < min(i0 + 4u, p.n); i++) {
        let o = i / p.chunk;
        let j = i - o * p.chunk;
        dst4[p.dst_base + o * p.dst_stride + j] = src4[p.src_base + o * p.src_stride + j];
    }
}
