// Grouped and depthwise 2-D convolution (groups > 1), NCHW: each invocation computes 4
// consecutive output pixels of one row for one output channel. The channel comes from the
// workgroup id, so its weights are uniform loads; the pixel block from the local id.
// Weights in their ONNX layout [Cout, Cin/groups, KH, KW]; KH, KW specialize the kernel size.

#include "common/conv.wgsl"
override KH: u32 = 3u;
override KW: u32 = 3u;

#include "common/grid.wgsl"
@group(0) @binding(1) var<storage, read> wt: array<f32>;


@compute @workgroup_size(WG) fn main(gid: Grid) {
    let tile = conv_tile(gid, p.total, p.chunks, p.cout, WG, p.owb, p.oh, 4u, 1u);
    if (!tile.live) { return; }
    let ix0 = tile.ox * p.sw - p.pl;
    let st = p.sw;
    let ci0 = (tile.block / p.cout_g) * p.cin_g;
    var acc = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin_g; ci++) {
        let xc = (tile.n * p.cin + ci0 + ci) * p.h;
        let wc = (tile.block * p.cin_g + ci) * KH;
        for (var ky = 0u; ky < KH; ky++) {
            let iy = tile.oy * p.sh + ky * p.dh - p.pt;
            if (iy >= p.h) { continue; }
            let row = (xc + iy) * p.w;
            let wr = (wc + ky) * KW;
            for (var kx = 0u; kx < KW; kx++) {
                let ix = ix0 + kx * p.dw;
                let wv = wt[wr + kx];
                acc += wv * vec4<f32>(ld(row, ix), ld(row, ix + st), ld(row, ix + 2u * st), ld(row, ix + 3u * st));
            }
        }
    }
    let b = bias[tile.block];
    let base = ((tile.n * p.cout + tile.block) * p.oh + tile.oy) * p.ow + tile.ox;
    put_row4(base, tile.ox, acc, b);
}
