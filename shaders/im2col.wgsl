// im2col of a dense 2-D conv (ops/conv_im2col.rs): the patch matrix cols[row, k] with row =
// (n, oy, ox) and k = (ci, ky, kx), each row padded with zeros to kp = 4 * kp4 columns (the
// product's vec4 K). A tap outside the input reads as the zero padding. One invocation per
// vec4 of cols: 4 consecutive taps of one output pixel.

#include "Im2colParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> cols: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Im2colParams;

fn tap(n: u32, oy: u32, ox: u32, k: u32) -> f32 {
    if (k >= p.k) { return 0.0; }
    let ci = k / p.taps;
    let t = k % p.taps;
    let iy = i32(oy * p.sh + (t / p.kw) * p.dh) - i32(p.pt);
    let ix = i32(ox * p.sw + (t % p.kw) * p.dw) - i32(p.pl);
    if (iy < 0 || ix < 0 || iy >= i32(p.h) || ix >= i32(p.w)) { return 0.0; }
    return x[((n * p.cin + ci) * p.h + u32(iy)) * p.w + u32(ix)];
}

fn element(i: u32) {
    let row = i / p.kp4;
    let k = (i % p.kp4) * 4u;
    let n = row / p.ohw;
    let px = row % p.ohw;
    let oy = px / p.ow;
    let ox = px % p.ow;
    cols[i] = vec4<f32>(tap(n, oy, ox, k), tap(n, oy, ox, k + 1u), tap(n, oy, ox, k + 2u),
                        tap(n, oy, ox, k + 3u));
}

#include "common/elements.wgsl"
