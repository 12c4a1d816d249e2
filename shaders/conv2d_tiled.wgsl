// Register-tiled 2-D convolution for groups == 1 (any kernel size, stride, dilation, padding).
// Each invocation computes a block of 4 output channels x 4 consecutive output pixels of one row:
// 16 accumulators, and per (ci, ky, kx) one vec4 weight load plus 4 input loads feed 16 FMAs.
// No workgroup memory, no barriers (they are coroutine switches on lavapipe).
// The output-channel block comes from the workgroup id only, so every weight load has the same
// address across a workgroup (a uniform load, broadcast, on CPU adapters); the pixel block comes
// from the local id.
// Weights are prepacked (conv2d_pack.wgsl) as wp[cb][ci][ky][kx] = vec4 of output channels
// 4cb..4cb+3 (zero beyond Cout). KH, KW specialize the kernel size so its loops unroll.
// BPW > 1 (maps of fewer 4-pixel units than lanes, e.g. 2x2 or 4x4): a workgroup takes BPW
// channel blocks, so its lanes are busy (their weight loads then differ).

#include "common/conv.wgsl"
override KH: u32 = 3u;
override KW: u32 = 3u;
override BPW: u32 = 1u;

#include "common/grid.wgsl"
@group(0) @binding(1) var<storage, read> wp: array<vec4<f32>>;


fn store(co: u32, oidx: u32, ox: u32, acc: vec4<f32>) {
    // acc holds 4 pixels of one output channel co.
    if (co >= p.cout) { return; }
    let b = bias[co];
    let base = oidx + co * p.oh * p.ow;
    put_row4(base, ox, acc, b);
}

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let nb = (p.cout + 3u) / 4u;
    let tile = conv_tile_packed(gid, p.total, p.chunks, p.blocks, nb, BPW, WG, p.owb, p.oh, 4u, 1u);
    if (!tile.live) { return; }
    // Per-pixel input column of kx = 0, and the step between the 4 pixels.
    let ix0 = tile.ox * p.sw - p.pl;
    let st = p.sw;
    // a_j: output pixel j, lanes = 4 output channels.
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin; ci++) {
        let xc = (tile.n * p.cin + ci) * p.h;
        let wc = (tile.block * p.cin + ci) * KH;
        for (var ky = 0u; ky < KH; ky++) {
            let iy = tile.oy * p.sh + ky * p.dh - p.pt;
            if (iy >= p.h) { continue; }
            let row = (xc + iy) * p.w;
            let wr = (wc + ky) * KW;
            for (var kx = 0u; kx < KW; kx++) {
                let ix = ix0 + kx * p.dw;
                let wv = wp[wr + kx];
                a0 += wv * ld(row, ix);
                a1 += wv * ld(row, ix + st);
                a2 += wv * ld(row, ix + 2u * st);
                a3 += wv * ld(row, ix + 3u * st);
            }
        }
    }
    let oidx = ((tile.n * p.cout) * p.oh + tile.oy) * p.ow + tile.ox;
    let co = tile.block * 4u;
    store(co, oidx, tile.ox, vec4<f32>(a0.x, a1.x, a2.x, a3.x));
    store(co + 1u, oidx, tile.ox, vec4<f32>(a0.y, a1.y, a2.y, a3.y));
    store(co + 2u, oidx, tile.ox, vec4<f32>(a0.z, a1.z, a2.z, a3.z));
    store(co + 3u, oidx, tile.ox, vec4<f32>(a0.w, a1.w, a2.w, a3.w));
}
