// Depth-to-space by 2 (the last step of a stride-2 ConvTranspose computed as a conv over its 4
// output phases): t [N, 4 C, H, W] with channel (2 a + b) C + c holding output pixel
// (2 m + a, 2 n + b) of channel c, to y [N, C, 2 H, 2 W]. Each invocation moves one vec4 of
// every phase (4 loads) into the 2 x 2 vec4s they interleave into (4 stores). W % 4 == 0.

#include "ShuffleParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> t: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: ShuffleParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n4) { return; }
    let q = i % p.w4;
    let m = (i / p.w4) % p.h;
    let nc = i / (p.w4 * p.h);
    let n = nc / p.c;
    let co = nc % p.c;
    let plane4 = p.h * p.w4;
    let src = ((n * 4u) * p.c + co) * plane4 + m * p.w4 + q;
    let step = p.c * plane4; // one phase further
    let p00 = t[src];
    let p01 = t[src + step];
    let p10 = t[src + 2u * step];
    let p11 = t[src + 3u * step];
    let row = 2u * p.w4; // output row length in vec4s
    let o0 = (nc * 2u * p.h + 2u * m) * row + 2u * q;
    y[o0] = vec4<f32>(p00.x, p01.x, p00.y, p01.y);
    y[o0 + 1u] = vec4<f32>(p00.z, p01.z, p00.w, p01.w);
    y[o0 + row] = vec4<f32>(p10.x, p11.x, p10.y, p11.y);
    y[o0 + row + 1u] = vec4<f32>(p10.z, p11.z, p10.w, p11.w);
}
