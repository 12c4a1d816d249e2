// 1x1 projection (a matmul over channels) for windowed attention: y = W x + b for every pixel,
// W [cout, cin]. Register-tiled without workgroup memory (barriers are slow on lavapipe): each
// invocation computes 8 output channels x 8 pixels (measured on lavapipe: ~30 % less CPU time
// than 8 x 4). A workgroup covers one block of 8 output channels and 64 x 8 pixels, so weight
// addresses are uniform across it. Loads clamp their index so the inner loop
// has no branches; only in-range results are written.
// LAYOUT 0: y is NCHW [N, cout, HW]; `rows` = cout.
// LAYOUT 1: y is the attention core's head-major q/k/v layout [N, 3, heads, HW, D4], D4 = D
//           rounded up to a multiple of 4 (the core reads vec4s). Output row r of that layout
//           is (which, head, jd) = (r / (heads D4), (r / D4) % heads, r % D4) and takes weight
//           row which C + head D + jd (torch's qkv order); rows with jd >= D are written as 0.
//           `rows` = 3 heads D4.

override LAYOUT: u32 = 0u;

#include "ProjParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: ProjParams;

// Weight row of output row r, or -1 when r is a padding row of LAYOUT 1 (or past the end).
fn weight_row(r: u32) -> i32 {
    if (r >= p.rows) { return -1; }
    if (LAYOUT == 0u) { return i32(r); }
    let jd = r % p.d4;
    if (jd >= p.d) { return -1; }
    let head = (r / p.d4) % p.heads;
    let which = r / (p.heads * p.d4);
    return i32(which * p.heads * p.d + head * p.d + jd);
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let g = group(gid);
    if (g >= p.groups) { return; }
    let pc = g % p.pchunks;
    let t = g / p.pchunks;
    let ob = t % p.oblocks;
    let n = t / p.oblocks;
    let p0 = (pc * 64u + gid.lid) * 8u;
    if (p0 >= p.hw) { return; }
    let o0 = ob * 8u;
    let last_p = p.hw - 1u;
    let pi = vec4<u32>(p0, min(p0 + 1u, last_p), min(p0 + 2u, last_p), min(p0 + 3u, last_p));
    let pj = vec4<u32>(min(p0 + 4u, last_p), min(p0 + 5u, last_p), min(p0 + 6u, last_p), min(p0 + 7u, last_p));
    var wrow: array<i32, 8>;
    var wo: array<u32, 8>;
    for (var k = 0u; k < 8u; k++) {
        wrow[k] = weight_row(o0 + k);
        wo[k] = u32(max(wrow[k], 0)) * p.cin;
    }
    var a0 = vec4<f32>(0.0);
    var b0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var b1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var b2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    var b3 = vec4<f32>(0.0);
    var a4 = vec4<f32>(0.0);
    var b4 = vec4<f32>(0.0);
    var a5 = vec4<f32>(0.0);
    var b5 = vec4<f32>(0.0);
    var a6 = vec4<f32>(0.0);
    var b6 = vec4<f32>(0.0);
    var a7 = vec4<f32>(0.0);
    var b7 = vec4<f32>(0.0);
    let w0 = wo[0];
    let w1 = wo[1];
    let w2 = wo[2];
    let w3 = wo[3];
    let w4 = wo[4];
    let w5 = wo[5];
    let w6 = wo[6];
    let w7 = wo[7];
    let xb = n * p.cin * p.hw;
    for (var c = 0u; c < p.cin; c++) {
        let xr = xb + c * p.hw;
        let xv = vec4<f32>(x[xr + pi.x], x[xr + pi.y], x[xr + pi.z], x[xr + pi.w]);
        let xu = vec4<f32>(x[xr + pj.x], x[xr + pj.y], x[xr + pj.z], x[xr + pj.w]);
        let wv0 = w[w0 + c];
        a0 += wv0 * xv;
        b0 += wv0 * xu;
        let wv1 = w[w1 + c];
        a1 += wv1 * xv;
        b1 += wv1 * xu;
        let wv2 = w[w2 + c];
        a2 += wv2 * xv;
        b2 += wv2 * xu;
        let wv3 = w[w3 + c];
        a3 += wv3 * xv;
        b3 += wv3 * xu;
        let wv4 = w[w4 + c];
        a4 += wv4 * xv;
        b4 += wv4 * xu;
        let wv5 = w[w5 + c];
        a5 += wv5 * xv;
        b5 += wv5 * xu;
        let wv6 = w[w6 + c];
        a6 += wv6 * xv;
        b6 += wv6 * xu;
        let wv7 = w[w7 + c];
        a7 += wv7 * xv;
        b7 += wv7 * xu;
    }
    var acc = array<vec4<f32>, 8>(a0, a1, a2, a3, a4, a5, a6, a7);
    var acc2 = array<vec4<f32>, 8>(b0, b1, b2, b3, b4, b5, b6, b7);
    for (var k = 0u; k < 8u; k++) {
        let o = o0 + k;
        if (o >= p.rows) { break; }
        var v = vec4<f32>(0.0);
        var v2 = vec4<f32>(0.0);
        if (wrow[k] >= 0) { v = acc[k] + b[wrow[k]]; v2 = acc2[k] + b[wrow[k]]; }
        for (var j = 0u; j < 8u; j++) {
            let px = p0 + j;
            if (px >= p.hw) { break; }
            if (LAYOUT == 0u) {
                y[(n * p.rows + o) * p.hw + px] = select(v2[j % 4u], v[j % 4u], j < 4u);
            } else {
                // row o of [3, heads, D4] -> [N, 3 heads, HW, D4]
                let which_head = o / p.d4;
                let jd = o - which_head * p.d4;
                y[((n * 3u * p.heads + which_head) * p.hw + px) * p.d4 + jd] = select(v2[j % 4u], v[j % 4u], j < 4u);
            }
        }
    }
}
