// Grouped and depthwise 2-D convolution (groups > 1), NCHW: each invocation computes 4
// consecutive output pixels of one row for one output channel. The channel comes from the
// workgroup id, so its weights are uniform loads; the pixel block from the local id.
// Weights in their ONNX layout [Cout, Cin/groups, KH, KW]; KH, KW specialize the kernel size.

override ACT: u32 = 0u; // 0 none, 1 relu, 2 leaky relu (alpha), 3 clip (alpha, beta)
override RES: u32 = 0u; // 0 none, 1 add residual before the activation, 2 after it
override WG: u32 = 64u;
override KH: u32 = 3u;
override KW: u32 = 3u;

struct Params {
    n: u32, cin: u32, h: u32, w: u32,
    cout: u32, oh: u32, ow: u32, groups: u32,
    kh: u32, kw: u32, sh: u32, sw: u32,
    dh: u32, dw: u32, pt: u32, pl: u32,
    cin_g: u32, cout_g: u32, blocks: u32, chunks: u32,
    alpha: f32, beta: f32, total: u32, owb: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> wt: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read> r: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<uniform> p: Params;

fn act(v: f32) -> f32 {
    switch ACT {
        case 1u: { return max(v, 0.0); }
        case 2u: { return select(v * p.alpha, v, v >= 0.0); }
        case 3u: { return clamp(v, p.alpha, p.beta); }
        default: { return v; }
    }
}

fn epilogue(v: f32, idx: u32) -> f32 {
    var o = v;
    if (RES == 1u) { o += r[idx]; }
    o = act(o);
    if (RES == 2u) { o += r[idx]; }
    return o;
}

fn ld(row: u32, ix: u32) -> f32 {
    return select(0.0, x[row + min(ix, p.w - 1u)], ix < p.w);
}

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
    if (ox < p.ow) { y[base] = epilogue(acc.x + b, base); }
    if (ox + 1u < p.ow) { y[base + 1u] = epilogue(acc.y + b, base + 1u); }
    if (ox + 2u < p.ow) { y[base + 2u] = epilogue(acc.z + b, base + 2u); }
    if (ox + 3u < p.ow) { y[base + 3u] = epilogue(acc.w + b, base + 3u); }
}
