// im2col of a dense 2-D conv (ops/conv_im2col.rs): the patch matrix cols[row, k] with row =
// (n, oy, ox) and k = (ci, ky, kx), each row padded with zeros to kp = 4 * kp4 columns (the
// product's vec4 K). A tap outside the input reads as the zero padding. One invocation per
// vec4 of cols: 4 consecutive taps of one output pixel (the tap decoded once, then stepped).

#include "Im2colParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> cols: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Im2colParams;

fn element(i: u32) {
    let row = i / p.kp4;
    let k0 = (i % p.kp4) * 4u;
    let n = row / p.ohw;
    let px = row % p.ohw;
    let y0 = i32((px / p.ow) * p.sh) - i32(p.pt);
    let x0 = i32((px % p.ow) * p.sw) - i32(p.pl);
    var ci = k0 / p.taps;
    let t = k0 % p.taps;
    var ky = t / p.kw;
    var kx = t % p.kw;
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let iy = y0 + i32(ky * p.dh);
        let ix = x0 + i32(kx * p.dw);
        if (k0 + j < p.k && iy >= 0 && ix >= 0 && iy < i32(p.h) && ix < i32(p.w)) {
            v[j] = x[((n * p.cin + ci) * p.h + u32(iy)) * p.w + u32(ix)];
        }
        kx += 1u;
        if (kx == p.kw) {
            kx = 0u;
            ky += 1u;
            if (ky == p.kh) {
                ky = 0u;
                ci += 1u;
            }
        }
    }
    cols[i] = v;
}

#include "common/elements.wgsl"
