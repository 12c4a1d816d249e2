// Transposed 2-D convolution with a 2x2 kernel and stride 2 (groups 1, dilation 1), the U-Net
// decoder's upsampling: every output pixel has exactly one contributing input pixel, so each
// invocation reads one input pixel (all Cin channels) and writes the 2x2 output pixels it
// covers for 4 output channels: 16 accumulators, one input load and four vec4 weight loads
// (uniform across the workgroup) per input channel. Deterministic, no barriers.
// Only used when every output pixel is covered (output padding <= end padding).
// Weights prepacked (conv_transpose2d_pack.wgsl): wp[cb][ci][ky*2+kx] = vec4 of 4 output channels.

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
@group(0) @binding(1) var<storage, read> wp: array<vec4<f32>>;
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

// Writes the 4 output channels of output pixel (oy, ox) (u32-wrapped negative = outside).
fn put(n: u32, cb: u32, oy: u32, ox: u32, acc: vec4<f32>) {
    if (oy >= p.oh || ox >= p.ow) { return; }
    let plane = p.oh * p.ow;
    let co = cb * 4u;
    var idx = ((n * p.cout + co) * p.oh + oy) * p.ow + ox;
    for (var c = 0u; c < 4u; c++) {
        if (co + c < p.cout) {
            y[idx] = epilogue(acc[c] + bias[co + c], idx);
        }
        idx += plane;
    }
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let g = wid.x + wid.y * nwg.x;
    if (g >= p.total) { return; }
    let chunk = g % p.chunks;
    let t = g / p.chunks;
    let cb = t % p.blocks;
    let n = t / p.blocks;
    let pix = chunk * WG + lid;
    let plane = p.h * p.w;
    if (pix >= plane) { return; }
    let iy = pix / p.w;
    let ix = pix % p.w;
    var a00 = vec4<f32>(0.0);
    var a01 = vec4<f32>(0.0);
    var a10 = vec4<f32>(0.0);
    var a11 = vec4<f32>(0.0);
    var xi = n * p.cin * plane + pix;
    var wi = cb * p.cin * 4u;
    for (var ci = 0u; ci < p.cin; ci++) {
        let v = x[xi];
        a00 += v * wp[wi];
        a01 += v * wp[wi + 1u];
        a10 += v * wp[wi + 2u];
        a11 += v * wp[wi + 3u];
        xi += plane;
        wi += 4u;
    }
    let oy = iy * 2u - p.pt;
    let ox = ix * 2u - p.pl;
    put(n, cb, oy, ox, a00);
    put(n, cb, oy, ox + 1u, a01);
    put(n, cb, oy + 1u, ox, a10);
    put(n, cb, oy + 1u, ox + 1u, a11);
}
