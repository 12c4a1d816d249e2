// 1x1 projection (a matmul over channels) for windowed attention: y = W x + b for every pixel,
// W [cout, cin]. Register-tiled without workgroup memory (barriers are slow on lavapipe): each
// invocation computes 4 output channels x 4 pixels; loads clamp their index so the inner loop
// has no branches, and only in-range results are written.
// LAYOUT 0: y is NCHW [N, cout, HW].
// LAYOUT 1: y is the attention core's head-major q/k/v layout [N, 3, heads, HW, D] with
//           cout = 3 C, output channel o = which * C + head * D + j (torch's qkv order).

override LAYOUT: u32 = 0u;

struct Params {
    n: u32,
    cin: u32,
    cout: u32,
    hw: u32,
    heads: u32,
    d: u32,
    oblocks: u32,
    pblocks: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid;
    let per_n = p.oblocks * p.pblocks;
    if (i >= p.n * per_n) { return; }
    let n = i / per_n;
    let r = i - n * per_n;
    // pixel blocks vary fastest: neighbouring invocations share the weights they load
    let ob = r / p.pblocks;
    let pb = r - ob * p.pblocks;
    let o0 = ob * 4u;
    let p0 = pb * 4u;
    let last_p = p.hw - 1u;
    let last_o = p.cout - 1u;
    let pi = vec4<u32>(min(p0, last_p), min(p0 + 1u, last_p), min(p0 + 2u, last_p), min(p0 + 3u, last_p));
    let wo = vec4<u32>(min(o0, last_o), min(o0 + 1u, last_o), min(o0 + 2u, last_o), min(o0 + 3u, last_o)) * p.cin;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    let xb = n * p.cin * p.hw;
    for (var c = 0u; c < p.cin; c++) {
        let xr = xb + c * p.hw;
        let xv = vec4<f32>(x[xr + pi.x], x[xr + pi.y], x[xr + pi.z], x[xr + pi.w]);
        a0 += w[wo.x + c] * xv;
        a1 += w[wo.y + c] * xv;
        a2 += w[wo.z + c] * xv;
        a3 += w[wo.w + c] * xv;
    }
    var acc = array<vec4<f32>, 4>(a0, a1, a2, a3);
    let cch = p.heads * p.d;
    for (var k = 0u; k < 4u; k++) {
        let o = o0 + k;
        if (o >= p.cout) { break; }
        let bias = b[o];
        for (var j = 0u; j < 4u; j++) {
            let px = p0 + j;
            if (px >= p.hw) { break; }
            let v = acc[k][j] + bias;
            if (LAYOUT == 0u) {
                y[(n * p.cout + o) * p.hw + px] = v;
            } else {
                let which = o / cch;
                let rem = o - which * cch;
                let head = rem / p.d;
                let jd = rem - head * p.d;
                y[(((n * 3u + which) * p.heads + head) * p.hw + px) * p.d + jd] = v;
            }
        }
    }
}
