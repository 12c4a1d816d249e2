// Direct 2-D convolution, NCHW, one output element per invocation: the generic fallback for any
// kernel size, stride, dilation, asymmetric padding and group count (the reference kernel the
// register-tiled variants are measured against).
// Bindings: x [N, Cin, H, W], w [Cout, Cin/groups, KH, KW], bias [Cout] (zeros when the op has
// none), r (residual, output shape; bound to x and never read when RES == 0), y [N, Cout, OH, OW].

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
    let ci0 = (co / p.cout_g) * p.cin_g;
    var acc = 0.0;
    for (var ci = 0u; ci < p.cin_g; ci++) {
        let xc = (n * p.cin + ci0 + ci) * p.h;
        let wc = (co * p.cin_g + ci) * p.kh;
        for (var ky = 0u; ky < p.kh; ky++) {
            // Signed arithmetic through wrapping: iy >= h also catches "negative" rows.
            let iy = oy * p.sh + ky * p.dh - p.pt;
            if (iy >= p.h) { continue; }
            for (var kx = 0u; kx < p.kw; kx++) {
                let ix = ox * p.sw + kx * p.dw - p.pl;
                if (ix >= p.w) { continue; }
                acc += x[(xc + iy) * p.w + ix] * wt[(wc + ky) * p.kw + kx];
            }
        }
    }
    y[i] = epilogue(acc + bias[co], i);
}
