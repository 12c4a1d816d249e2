// Grouped and depthwise 2-D convolution (groups > 1), NCHW: each invocation computes 4
// consecutive output pixels of one row for one output channel. The channel comes from the
// workgroup id, so its weights are uniform loads; the pixel block from the local id.
// Weights in their ONNX layout [Cout, Cin/groups, KH, KW]; KH, KW specialize the kernel size.

#include "common/conv.wgsl"
override KH: u32 = 3u;
override KW: u32 = 3u;

@group(0) @binding(1) var<storage, read> wt: array<f32>;


@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let g = wid.x + wid.y * nwg.x;
    if (g >= p.total) { return; }
    let chunk = g % p.chunks;
    let t = g / p.chunks;
    let co = t % p.cout;
    let n = t / p.cout;
    let pix = chunk * WG + lid;
    if (pix >= p.oh * p.owb) { return; }
    let oy = pix / p.owb;
    let ox = (pix % p.owb) * 4u;
    let ix0 = ox * p.sw - p.pl;
    let st = p.sw;
    let ci0 = (co / p.cout_g) * p.cin_g;
    var acc = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin_g; ci++) {
        let xc = (n * p.cin + ci0 + ci) * p.h;
        let wc = (co * p.cin_g + ci) * KH;
        for (var ky = 0u; ky < KH; ky++) {
            let iy = oy * p.sh + ky * p.dh - p.pt;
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
    let b = bias[co];
    let base = ((n * p.cout + co) * p.oh + oy) * p.ow + ox;
    put_row4(base, ox, acc, b);
}
