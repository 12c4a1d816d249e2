// Strided copy: dst[dst_base + sum_k i_k * dst_strides[k]] = src[src_base + sum_k i_k * src_strides[k]]
// for every multi-index i of `shape`. One kernel serves Transpose, Slice (negative steps too),
// Expand (stride 0), Split and Concat along any axis (each input copied into its region).
// Each invocation copies RUN consecutive elements of the last axis (RUN divides its size): the
// multi-index decode (an integer division per axis, scalar per lane on a CPU) is paid once per
// run instead of once per element.

override RUN: u32 = 1u;

#include "CopyParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<uniform> p: CopyParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let inv = flat(gid, 256u);
    if (inv >= p.n) { return; }
    var rem = inv * RUN;
    var s = p.src_base;
    var d = p.dst_base;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let size = p.shape[k / 4][k % 4];
        let c = i32(rem % size);
        rem = rem / size;
        s = s + c * p.src_strides[k / 4][k % 4];
        d = d + c * p.dst_strides[k / 4][k % 4];
    }
    let last = max(i32(p.rank) - 1, 0);
    let ss = p.src_strides[last / 4][last % 4];
    let ds = p.dst_strides[last / 4][last % 4];
    for (var j = 0; j < i32(RUN); j++) {
        dst[u32(d + j * ds)] = src[u32(s + j * ss)];
    }
}

