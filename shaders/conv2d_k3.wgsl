// 3x3 convolution, stride 1, dilation 1, pad-left 1, groups 1, W % 4 == 0: the U-Net's workhorse.
// Each invocation computes 2 output row(s) x 8 consecutive output pixels x 4 output channels
// (16 vec4 accumulators). Per input channel and input row it loads the row window
// [ox0 - 4, ox0 + 12) as four vec4s and reuses it for every kernel tap and output row it feeds;
// weights come from the 64 KiB uniform block (one vector gather per component on lavapipe,
// where a storage load is a per-lane loop). No workgroup memory, no barriers.
// Unrolled by hand (the tap and pixel loops are written out) so no local array is indexed
// dynamically. See docs/performance.md for how this shape was chosen.

override ACT: u32 = 0u; // 0 none, 1 relu, 2 leaky relu (alpha), 3 clip (alpha, beta)
override RES: u32 = 0u; // 0 none, 1 add residual before the activation, 2 after it
override WG: u32 = 64u;

struct Params {
    n: u32, cin: u32, h: u32, w: u32,
    cout: u32, oh: u32, ow: u32, pt: u32,
    blocks: u32, chunks: u32, total: u32, owb: u32,
    cb0: u32, alpha: f32, beta: f32, _pad: u32,
    // wt[((cbl * cin + ci) * 3 + ky) * 3 + kx] = vec4 over output channels 4 (cb0 + cbl) .. + 3.
    wt: array<vec4<f32>, 4092>,
}

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> bias: array<f32>;
@group(0) @binding(2) var<storage, read> r: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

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

// The vec4 at column block cb of input row iy (both wrap when negative), zero outside.
fn ldv(plane: u32, iy: u32, cb: u32, w4: u32) -> vec4<f32> {
    let ok = cb < w4 && iy < p.h;
    return select(vec4<f32>(0.0), x[plane + min(iy, p.h - 1u) * w4 + min(cb, w4 - 1u)], ok);
}

fn store(co: u32, oy: u32, ox: u32, n: u32, a: vec4<f32>, b: vec4<f32>) {
    if (co >= p.cout || oy >= p.oh) { return; }
    let bv = bias[co];
    let i = ((n * p.cout + co) * p.oh + oy) * p.ow + ox;
    if (ox + 8u <= p.ow) {
        y[i] = epilogue(a.x + bv, i);
        y[i + 1u] = epilogue(a.y + bv, i + 1u);
        y[i + 2u] = epilogue(a.z + bv, i + 2u);
        y[i + 3u] = epilogue(a.w + bv, i + 3u);
        y[i + 4u] = epilogue(b.x + bv, i + 4u);
        y[i + 5u] = epilogue(b.y + bv, i + 5u);
        y[i + 6u] = epilogue(b.z + bv, i + 6u);
        y[i + 7u] = epilogue(b.w + bv, i + 7u);
        return;
    }
    let v = array<f32, 8>(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w);
    for (var j = 0u; j < 8u; j++) {
        if (ox + j < p.ow) { y[i + j] = epilogue(v[j] + bv, i + j); }
    }
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let g = wid.x + wid.y * nwg.x;
    if (g >= p.total) { return; }
    let chunk = g % p.chunks;
    let t = g / p.chunks;
    let cbl = (t % p.blocks) * 1u;
    let n = t / p.blocks;
    let pix = chunk * WG + lid;
    let rows = (p.oh + 1u) / 2u;
    if (pix >= rows * p.owb) { return; }
    let oy = (pix / p.owb) * 2u;
    let ox = (pix % p.owb) * 8u;
    let w4 = p.w / 4u;
    let b0 = ox / 4u - 1u; // window block of column ox - 4 (wraps at the left edge)
    var a0_0_0 = vec4<f32>(0.0);
    var a0_0_1 = vec4<f32>(0.0);
    var a0_0_2 = vec4<f32>(0.0);
    var a0_0_3 = vec4<f32>(0.0);
    var a0_0_4 = vec4<f32>(0.0);
    var a0_0_5 = vec4<f32>(0.0);
    var a0_0_6 = vec4<f32>(0.0);
    var a0_0_7 = vec4<f32>(0.0);
    var a1_0_0 = vec4<f32>(0.0);
    var a1_0_1 = vec4<f32>(0.0);
    var a1_0_2 = vec4<f32>(0.0);
    var a1_0_3 = vec4<f32>(0.0);
    var a1_0_4 = vec4<f32>(0.0);
    var a1_0_5 = vec4<f32>(0.0);
    var a1_0_6 = vec4<f32>(0.0);
    var a1_0_7 = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin; ci++) {
        let plane = (n * p.cin + ci) * p.h * w4;
        let wb0 = ((cbl + 0u) * p.cin + ci) * 9u;
        {
            let iy = oy + 0u - p.pt;
            let v0 = ldv(plane, iy, b0 + 0u, w4);
            let v1 = ldv(plane, iy, b0 + 1u, w4);
            let v2 = ldv(plane, iy, b0 + 2u, w4);
            let v3 = ldv(plane, iy, b0 + 3u, w4);
            let w0_0_0 = p.wt[wb0 + 0u];
            let w0_0_1 = p.wt[wb0 + 1u];
            let w0_0_2 = p.wt[wb0 + 2u];
            a0_0_0 += w0_0_0 * v0.w;
            a0_0_1 += w0_0_0 * v1.x;
            a0_0_2 += w0_0_0 * v1.y;
            a0_0_3 += w0_0_0 * v1.z;
            a0_0_4 += w0_0_0 * v1.w;
            a0_0_5 += w0_0_0 * v2.x;
            a0_0_6 += w0_0_0 * v2.y;
            a0_0_7 += w0_0_0 * v2.z;
            a0_0_0 += w0_0_1 * v1.x;
            a0_0_1 += w0_0_1 * v1.y;
            a0_0_2 += w0_0_1 * v1.z;
            a0_0_3 += w0_0_1 * v1.w;
            a0_0_4 += w0_0_1 * v2.x;
            a0_0_5 += w0_0_1 * v2.y;
            a0_0_6 += w0_0_1 * v2.z;
            a0_0_7 += w0_0_1 * v2.w;
            a0_0_0 += w0_0_2 * v1.y;
            a0_0_1 += w0_0_2 * v1.z;
            a0_0_2 += w0_0_2 * v1.w;
            a0_0_3 += w0_0_2 * v2.x;
            a0_0_4 += w0_0_2 * v2.y;
            a0_0_5 += w0_0_2 * v2.z;
            a0_0_6 += w0_0_2 * v2.w;
            a0_0_7 += w0_0_2 * v3.x;
        }
        {
            let iy = oy + 1u - p.pt;
            let v0 = ldv(plane, iy, b0 + 0u, w4);
            let v1 = ldv(plane, iy, b0 + 1u, w4);
            let v2 = ldv(plane, iy, b0 + 2u, w4);
            let v3 = ldv(plane, iy, b0 + 3u, w4);
            let w0_0_0 = p.wt[wb0 + 3u];
            let w0_0_1 = p.wt[wb0 + 4u];
            let w0_0_2 = p.wt[wb0 + 5u];
            a0_0_0 += w0_0_0 * v0.w;
            a0_0_1 += w0_0_0 * v1.x;
            a0_0_2 += w0_0_0 * v1.y;
            a0_0_3 += w0_0_0 * v1.z;
            a0_0_4 += w0_0_0 * v1.w;
            a0_0_5 += w0_0_0 * v2.x;
            a0_0_6 += w0_0_0 * v2.y;
            a0_0_7 += w0_0_0 * v2.z;
            a0_0_0 += w0_0_1 * v1.x;
            a0_0_1 += w0_0_1 * v1.y;
            a0_0_2 += w0_0_1 * v1.z;
            a0_0_3 += w0_0_1 * v1.w;
            a0_0_4 += w0_0_1 * v2.x;
            a0_0_5 += w0_0_1 * v2.y;
            a0_0_6 += w0_0_1 * v2.z;
            a0_0_7 += w0_0_1 * v2.w;
            a0_0_0 += w0_0_2 * v1.y;
            a0_0_1 += w0_0_2 * v1.z;
            a0_0_2 += w0_0_2 * v1.w;
            a0_0_3 += w0_0_2 * v2.x;
            a0_0_4 += w0_0_2 * v2.y;
            a0_0_5 += w0_0_2 * v2.z;
            a0_0_6 += w0_0_2 * v2.w;
            a0_0_7 += w0_0_2 * v3.x;
            let w1_0_0 = p.wt[wb0 + 0u];
            let w1_0_1 = p.wt[wb0 + 1u];
            let w1_0_2 = p.wt[wb0 + 2u];
            a1_0_0 += w1_0_0 * v0.w;
            a1_0_1 += w1_0_0 * v1.x;
            a1_0_2 += w1_0_0 * v1.y;
            a1_0_3 += w1_0_0 * v1.z;
            a1_0_4 += w1_0_0 * v1.w;
            a1_0_5 += w1_0_0 * v2.x;
            a1_0_6 += w1_0_0 * v2.y;
            a1_0_7 += w1_0_0 * v2.z;
            a1_0_0 += w1_0_1 * v1.x;
            a1_0_1 += w1_0_1 * v1.y;
            a1_0_2 += w1_0_1 * v1.z;
            a1_0_3 += w1_0_1 * v1.w;
            a1_0_4 += w1_0_1 * v2.x;
            a1_0_5 += w1_0_1 * v2.y;
            a1_0_6 += w1_0_1 * v2.z;
            a1_0_7 += w1_0_1 * v2.w;
            a1_0_0 += w1_0_2 * v1.y;
            a1_0_1 += w1_0_2 * v1.z;
            a1_0_2 += w1_0_2 * v1.w;
            a1_0_3 += w1_0_2 * v2.x;
            a1_0_4 += w1_0_2 * v2.y;
            a1_0_5 += w1_0_2 * v2.z;
            a1_0_6 += w1_0_2 * v2.w;
            a1_0_7 += w1_0_2 * v3.x;
        }
        {
            let iy = oy + 2u - p.pt;
            let v0 = ldv(plane, iy, b0 + 0u, w4);
            let v1 = ldv(plane, iy, b0 + 1u, w4);
            let v2 = ldv(plane, iy, b0 + 2u, w4);
            let v3 = ldv(plane, iy, b0 + 3u, w4);
            let w0_0_0 = p.wt[wb0 + 6u];
            let w0_0_1 = p.wt[wb0 + 7u];
            let w0_0_2 = p.wt[wb0 + 8u];
            a0_0_0 += w0_0_0 * v0.w;
            a0_0_1 += w0_0_0 * v1.x;
            a0_0_2 += w0_0_0 * v1.y;
            a0_0_3 += w0_0_0 * v1.z;
            a0_0_4 += w0_0_0 * v1.w;
            a0_0_5 += w0_0_0 * v2.x;
            a0_0_6 += w0_0_0 * v2.y;
            a0_0_7 += w0_0_0 * v2.z;
            a0_0_0 += w0_0_1 * v1.x;
            a0_0_1 += w0_0_1 * v1.y;
            a0_0_2 += w0_0_1 * v1.z;
            a0_0_3 += w0_0_1 * v1.w;
            a0_0_4 += w0_0_1 * v2.x;
            a0_0_5 += w0_0_1 * v2.y;
            a0_0_6 += w0_0_1 * v2.z;
            a0_0_7 += w0_0_1 * v2.w;
            a0_0_0 += w0_0_2 * v1.y;
            a0_0_1 += w0_0_2 * v1.z;
            a0_0_2 += w0_0_2 * v1.w;
            a0_0_3 += w0_0_2 * v2.x;
            a0_0_4 += w0_0_2 * v2.y;
            a0_0_5 += w0_0_2 * v2.z;
            a0_0_6 += w0_0_2 * v2.w;
            a0_0_7 += w0_0_2 * v3.x;
            let w1_0_0 = p.wt[wb0 + 3u];
            let w1_0_1 = p.wt[wb0 + 4u];
            let w1_0_2 = p.wt[wb0 + 5u];
            a1_0_0 += w1_0_0 * v0.w;
            a1_0_1 += w1_0_0 * v1.x;
            a1_0_2 += w1_0_0 * v1.y;
            a1_0_3 += w1_0_0 * v1.z;
            a1_0_4 += w1_0_0 * v1.w;
            a1_0_5 += w1_0_0 * v2.x;
            a1_0_6 += w1_0_0 * v2.y;
            a1_0_7 += w1_0_0 * v2.z;
            a1_0_0 += w1_0_1 * v1.x;
            a1_0_1 += w1_0_1 * v1.y;
            a1_0_2 += w1_0_1 * v1.z;
            a1_0_3 += w1_0_1 * v1.w;
            a1_0_4 += w1_0_1 * v2.x;
            a1_0_5 += w1_0_1 * v2.y;
            a1_0_6 += w1_0_1 * v2.z;
            a1_0_7 += w1_0_1 * v2.w;
            a1_0_0 += w1_0_2 * v1.y;
            a1_0_1 += w1_0_2 * v1.z;
            a1_0_2 += w1_0_2 * v1.w;
            a1_0_3 += w1_0_2 * v2.x;
            a1_0_4 += w1_0_2 * v2.y;
            a1_0_5 += w1_0_2 * v2.z;
            a1_0_6 += w1_0_2 * v2.w;
            a1_0_7 += w1_0_2 * v3.x;
        }
        {
            let iy = oy + 3u - p.pt;
            let v0 = ldv(plane, iy, b0 + 0u, w4);
            let v1 = ldv(plane, iy, b0 + 1u, w4);
            let v2 = ldv(plane, iy, b0 + 2u, w4);
            let v3 = ldv(plane, iy, b0 + 3u, w4);
            let w1_0_0 = p.wt[wb0 + 6u];
            let w1_0_1 = p.wt[wb0 + 7u];
            let w1_0_2 = p.wt[wb0 + 8u];
            a1_0_0 += w1_0_0 * v0.w;
            a1_0_1 += w1_0_0 * v1.x;
            a1_0_2 += w1_0_0 * v1.y;
            a1_0_3 += w1_0_0 * v1.z;
            a1_0_4 += w1_0_0 * v1.w;
            a1_0_5 += w1_0_0 * v2.x;
            a1_0_6 += w1_0_0 * v2.y;
            a1_0_7 += w1_0_0 * v2.z;
            a1_0_0 += w1_0_1 * v1.x;
            a1_0_1 += w1_0_1 * v1.y;
            a1_0_2 += w1_0_1 * v1.z;
            a1_0_3 += w1_0_1 * v1.w;
            a1_0_4 += w1_0_1 * v2.x;
            a1_0_5 += w1_0_1 * v2.y;
            a1_0_6 += w1_0_1 * v2.z;
            a1_0_7 += w1_0_1 * v2.w;
            a1_0_0 += w1_0_2 * v1.y;
            a1_0_1 += w1_0_2 * v1.z;
            a1_0_2 += w1_0_2 * v1.w;
            a1_0_3 += w1_0_2 * v2.x;
            a1_0_4 += w1_0_2 * v2.y;
            a1_0_5 += w1_0_2 * v2.z;
            a1_0_6 += w1_0_2 * v2.w;
            a1_0_7 += w1_0_2 * v3.x;
        }
    }
    store((p.cb0 + cbl + 0u) * 4u + 0u, oy + 0u, ox, n, vec4<f32>(a0_0_0.x, a0_0_1.x, a0_0_2.x, a0_0_3.x), vec4<f32>(a0_0_4.x, a0_0_5.x, a0_0_6.x, a0_0_7.x));
    store((p.cb0 + cbl + 0u) * 4u + 1u, oy + 0u, ox, n, vec4<f32>(a0_0_0.y, a0_0_1.y, a0_0_2.y, a0_0_3.y), vec4<f32>(a0_0_4.y, a0_0_5.y, a0_0_6.y, a0_0_7.y));
    store((p.cb0 + cbl + 0u) * 4u + 2u, oy + 0u, ox, n, vec4<f32>(a0_0_0.z, a0_0_1.z, a0_0_2.z, a0_0_3.z), vec4<f32>(a0_0_4.z, a0_0_5.z, a0_0_6.z, a0_0_7.z));
    store((p.cb0 + cbl + 0u) * 4u + 3u, oy + 0u, ox, n, vec4<f32>(a0_0_0.w, a0_0_1.w, a0_0_2.w, a0_0_3.w), vec4<f32>(a0_0_4.w, a0_0_5.w, a0_0_6.w, a0_0_7.w));
    store((p.cb0 + cbl + 0u) * 4u + 0u, oy + 1u, ox, n, vec4<f32>(a1_0_0.x, a1_0_1.x, a1_0_2.x, a1_0_3.x), vec4<f32>(a1_0_4.x, a1_0_5.x, a1_0_6.x, a1_0_7.x));
    store((p.cb0 + cbl + 0u) * 4u + 1u, oy + 1u, ox, n, vec4<f32>(a1_0_0.y, a1_0_1.y, a1_0_2.y, a1_0_3.y), vec4<f32>(a1_0_4.y, a1_0_5.y, a1_0_6.y, a1_0_7.y));
    store((p.cb0 + cbl + 0u) * 4u + 2u, oy + 1u, ox, n, vec4<f32>(a1_0_0.z, a1_0_1.z, a1_0_2.z, a1_0_3.z), vec4<f32>(a1_0_4.z, a1_0_5.z, a1_0_6.z, a1_0_7.z));
    store((p.cb0 + cbl + 0u) * 4u + 3u, oy + 1u, ox, n, vec4<f32>(a1_0_0.w, a1_0_1.w, a1_0_2.w, a1_0_3.w), vec4<f32>(a1_0_4.w, a1_0_5.w, a1_0_6.w, a1_0_7.w));
}
