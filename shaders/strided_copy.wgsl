// Strided copy: dst[dst_base + sum_k i_k * dst_strides[k]] = src[src_base + sum_k i_k * src_strides[k]]
// for every multi-index i of `shape`. One kernel serves Transpose, Slice (negative steps too),
// Expand (stride 0), Split and Concat along any axis (each input copied into its region).
// Each invocation copies RUN consecutive elements of the last axis (RUN divides its size): the
// multi-index decode (an integer division per axis, scalar per lane on a CPU) is paid once per
// run instead of once per element.

override RUN: u32 = 1u;

#include "CopyParams"

// The source and destination offsets of element i: the multi-index decoded once, last axis
// first.
fn offsets(i: u32) -> vec2<i32> {
    var rem = i;
    var o = vec2<i32>(p.src_base, p.dst_base);
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let size = p.shape[k / 4][k % 4];
        let c = i32(rem % size);
        rem = rem / size;
        o = o + c * vec2<i32>(p.src_strides[k / 4][k % 4], p.dst_strides[k / 4][k % 4]);
    }
    return o;
}

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<uniform> p: CopyParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let inv = flat(gid, 256u);
    if (inv >= p.n) { return; }
    let o = offsets(inv * RUN);
    let last = max(i32(p.rank) - 1, 0);
    let ss = p.src_strides[last / 4][last % 4];
    let ds = p.dst_strides[last / 4][last % 4];
    for (var j = 0; j < i32(RUN); j++) {
        dst[u32(o.y + j * ds)] = src[u32(o.x + j * ss)];
    }
}

// The vec4 entry: the last axis contiguous on both sides and of whole vec4s, every base and
// other stride a multiple of 4 (a slice or split part along the last axis, a Gather of rows):
// RUN vec4s per invocation (RUN divides the last axis's vec4 count), a quarter of the loads.
// Only this entry uses src4 / dst4.
@group(0) @binding(0) var<storage, read> src4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> dst4: array<vec4<f32>>;

@compute @workgroup_size(64) fn main_v4(gid: Grid) {
    let inv = flat(gid, 64u);
    if (inv >= p.n) { return; }
    let o = vec2<u32>(offsets(inv * RUN * 4u)) / 4u;
    for (var j = 0u; j < RUN; j++) {
        dst4[o.y + j] = src4[o.x + j];
    }
}
