// The direct kernels' entry (conv2d_direct, conv_transpose2d_direct): one output element per
// invocation, y[i] with i = ((n Cout + co) OH + oy) OW + ox, its sum from the includer's
// `fn sum(n: u32, co: u32, oy: u32, ox: u32) -> f32`.
#include "common/conv.wgsl"

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let i = flat(gid, WG);
    if (i >= p.total) { return; }
    let ox = i % p.ow;
    var t = i / p.ow;
    let oy = t % p.oh;
    t = t / p.oh;
    let co = t % p.cout;
    let n = t / p.cout;
    y[i] = epilogue(sum(n, co, oy, ox) + bias[co], i);
}
