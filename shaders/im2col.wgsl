// im2col of a dense 2-D conv (ops/conv_im2col.rs). `main`: the patch matrix cols[row, k] with
// row = (n, oy, ox) and k = (ci, ky, kx), each row padded with zeros to kp = 4 * kp4 columns
// (the product's vec4 K); one invocation per vec4 of cols: 4 consecutive taps of one output
// pixel (the tap decoded once, then stepped). `main_t`: the same transposed for one image,
// cols[k, pixel] (kp rows of OH OW = 4 m4 pixels), one invocation per 4 consecutive pixels of
// one tap. A tap outside the input reads as the zero padding; rows k >= K are zeros.

#include "Im2colParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> cols: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Im2colParams;

fn element(i: u32) {
    let row = i / p.kp4;
    let k0 = (i % p.kp4) * 4u;
    let n = row / p.ohw;
    let px = row % p.ohw;
    let y0 = i32((px / p.ow) * p.sd.x) - i32(p.pad.x);
    let x0 = i32((px % p.ow) * p.sd.y) - i32(p.pad.y);
    var ci = k0 / p.taps;
    let t = k0 % p.taps;
    var ky = t / p.kw;
    var kx = t % p.kw;
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let iy = y0 + i32(ky * p.sd.z);
        let ix = x0 + i32(kx * p.sd.w);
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

// `main_t`: the tap decoded once, the 4 pixels stepped along the output row.
@compute @workgroup_size(256) fn main_t(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    let k = i / p.m4;
    var v = vec4<f32>(0.0);
    if (k < p.k) {
        let t = k % p.taps;
        let dy = i32((t / p.kw) * p.sd.z) - i32(p.pad.x);
        let dx = i32((t % p.kw) * p.sd.w) - i32(p.pad.y);
        let plane = (k / p.taps) * p.h;
        let px0 = (i % p.m4) * 4u;
        var oy = px0 / p.ow;
        var ox = px0 % p.ow;
        for (var j = 0u; j < 4u; j++) {
            let iy = i32(oy * p.sd.x) + dy;
            let ix = i32(ox * p.sd.y) + dx;
            if (iy >= 0 && ix >= 0 && iy < i32(p.h) && ix < i32(p.w)) {
                v[j] = x[(plane + u32(iy)) * p.w + u32(ix)];
            }
            ox += 1u;
            if (ox == p.ow) {
                ox = 0u;
                oy += 1u;
            }
        }
    }
    cols[i] = v;
}
