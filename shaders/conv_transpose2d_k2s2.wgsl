// Transposed 2-D convolution with a 2x2 kernel and stride 2 (groups 1, dilation 1), the U-Net
// decoder's upsampling: every output pixel has exactly one contributing input pixel, so each
// invocation reads one input pixel (all Cin channels) and writes the 2x2 output pixels it
// covers for 4 output channels: 16 accumulators, one input load and four vec4 weight loads
// (uniform across the workgroup) per input channel. Deterministic, no barriers.
// Only used when every output pixel is covered (output padding <= end padding).
// Weights prepacked (conv2d_pack.wgsl, TRANSPOSE): wp[cb][ci][ky*2+kx] = vec4 of 4 output channels.

#include "common/conv.wgsl"
#include "common/grid.wgsl"
@group(0) @binding(1) var<storage, read> wp: array<vec4<f32>>;

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let tile = conv_tile(gid, p.total, p.chunks, p.blocks, WG, p.w, p.h, 1u, 1u);
    if (!tile.live) { return; }
    let plane = p.h * p.w;
    var a00 = vec4<f32>(0.0);
    var a01 = vec4<f32>(0.0);
    var a10 = vec4<f32>(0.0);
    var a11 = vec4<f32>(0.0);
    var xi = tile.n * p.cin * plane + (tile.oy * p.w + tile.ox);
    var wi = tile.block * p.cin * 4u;
    for (var ci = 0u; ci < p.cin; ci++) {
        let v = x[xi];
        a00 += v * wp[wi];
        a01 += v * wp[wi + 1u];
        a10 += v * wp[wi + 2u];
        a11 += v * wp[wi + 3u];
        xi += plane;
        wi += 4u;
    }
    let oy = tile.oy * 2u - p.pt;
    let ox = tile.ox * 2u - p.pl;
    put(tile.n, tile.block, oy, ox, a00);
    put(tile.n, tile.block, oy, ox + 1u, a01);
    put(tile.n, tile.block, oy + 1u, ox, a10);
    put(tile.n, tile.block, oy + 1u, ox + 1u, a11);
}
