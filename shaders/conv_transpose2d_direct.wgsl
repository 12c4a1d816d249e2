// Transposed 2-D convolution (ONNX ConvTranspose), NCHW, gather form: each invocation computes
// one output element by summing the inputs that contribute to it, so the result is
// deterministic and needs no atomics or barriers. Any kernel, stride, dilation, padding,
// output padding and group count.
// Output pixel oy receives input row iy through kernel row ky when oy + pt = iy * sh + ky * dh.
// Bindings: x [N, Cin, H, W], w [Cin, Cout/groups, KH, KW], bias [Cout] (zeros when absent),
// r (residual, output shape; bound to x and unread when RES == 0), y [N, Cout, OH, OW].

override ACT: u32 = 0u; // 0 none, 1 relu, 2 leaky relu (alpha), 3 clip (alpha, beta)
override RES: u32 = 0u; // 0 none, 1 add residual before the activation, 2 after it
override WG: u32 = 64u;

struct Params {
    n: u32, cin: u32, h: u32, w: u32,
    cout: u32, oh: u32, ow: u32, groups: u32,
    kh: u32, kw: u32, sh: u32, sw: u32,
    dh: u32, dw: u32, pt: u32, pl: u32,
    cin_g: u32, cout_g: u32, blocks: u32, chunks: u32,
    alpha: f32, beta: f32, total: u32, _pad: u32,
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

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = (wid.x + wid.y * nwg.x) * WG + lid;
    if (i >= p.total) { return; }
    let ox = i % p.ow;
    var t = i / p.ow;
    let oy = t % p.oh;
    t = t / p.oh;
    let co = t % p.cout;
    let n = t / p.cout;
    let g = co / p.cout_g;
    let cog = co % p.cout_g;
    var acc = 0.0;
    for (var ky = 0u; ky < p.kh; ky++) {
        let ty = i32(oy + p.pt) - i32(ky * p.dh);
        if (ty < 0 || ty % i32(p.sh) != 0) { continue; }
        let iy = u32(ty) / p.sh;
        if (iy >= p.h) { continue; }
        for (var kx = 0u; kx < p.kw; kx++) {
            let tx = i32(ox + p.pl) - i32(kx * p.dw);
            if (tx < 0 || tx % i32(p.sw) != 0) { continue; }
            let ix = u32(tx) / p.sw;
            if (ix >= p.w) { continue; }
            for (var c = 0u; c < p.cin_g; c++) {
                let ci = g * p.cin_g + c;
                acc += x[((n * p.cin + ci) * p.h + iy) * p.w + ix]
                     * wt[((ci * p.cout_g + cog) * p.kh + ky) * p.kw + kx];
            }
        }
    }
    y[i] = epilogue(acc + bias[co], i);
}
