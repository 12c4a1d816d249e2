// Register-tiled 2-D convolution for the common dense case: groups 1, stride 1, dilation 1,
// W % 4 == 0 (input rows are whole vec4s), pad-left PL <= 4 and KW - PL <= 5, and weights of
// one dispatch that fit the 64 KiB uniform block (the op splits Cout over several dispatches).
// Each invocation computes 4 output channels x 8 consecutive output pixels of one row
// (32 accumulators). Per (ci, ky) it reads the input row window [ox0 - 4, ox0 + 12) as four
// vec4 loads and KW weight vec4s, then does 8 x 4 x KW FMAs.
// Why this shape (lavapipe, see docs/performance.md): a storage-buffer load is a loop over the
// SIMD lanes with a bounds branch per component, so the kernel loads whole vec4s, reuses each
// loaded row window across the kx taps, and reads the weights from the uniform block, where a
// load is one vector gather. No workgroup memory, no barriers.
// KH, KW, PL specialize the kernel; KW == 3 with PL == 1 (the 3x3 "same" conv) is unrolled by hand.

alias act_t = f32;
#include "common/epilogue.wgsl"
override WG: u32 = 64u;
override KH: u32 = 3u;
override KW: u32 = 3u;
override PL: u32 = 1u;

#include "Row8Uniform"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> bias: array<f32>;
@group(0) @binding(2) var<storage, read> r: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: Row8Uniform;

// The vec4 at input column block `cb` (column 4 * cb) of a row, zero outside the row
// (cb wraps for negative blocks).
fn ldv(row4: u32, cb: u32, w4: u32) -> vec4<f32> {
    return select(vec4<f32>(0.0), x[row4 + min(cb, w4 - 1u)], cb < w4);
}

fn store(co: u32, base: u32, ox: u32, a: vec4<f32>, b: vec4<f32>) {
    if (co >= p.cout) { return; }
    let bv = bias[co];
    let i = base + co * p.oh * p.ow;
    let v = array<f32, 8>(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w);
    for (var j = 0u; j < 8u; j++) {
        if (ox + j < p.ow) { y[i + j] = epilogue(v[j] + bv, i + j); }
    }
}

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let tile = conv_tile(gid, p.total, p.chunks, p.blocks, WG, p.owb, p.oh, 8u, 1u);
    if (!tile.live) { return; }
    let w4 = p.w / 4u;
    let b0 = tile.ox / 4u - 1u; // first window block (column tile.ox - 4), wraps at the left edge
    // a_j: output pixel tile.ox + j, lanes = 4 output channels.
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    var a4 = vec4<f32>(0.0);
    var a5 = vec4<f32>(0.0);
    var a6 = vec4<f32>(0.0);
    var a7 = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.ncin; ci++) {
        let xc = (tile.n * p.cin + p.ci0 + ci) * p.h;
        let wc = (tile.block * p.ncin + ci) * KH;
        for (var ky = 0u; ky < KH; ky++) {
            let iy = tile.oy + ky - p.pt;
            if (iy >= p.h) { continue; }
            let row4 = (xc + iy) * w4;
            let v0 = ldv(row4, b0, w4);
            let v1 = ldv(row4, b0 + 1u, w4);
            let v2 = ldv(row4, b0 + 2u, w4);
            let v3 = ldv(row4, b0 + 3u, w4);
            let wr = (wc + ky) * KW;
            if (KW == 3u && PL == 1u) {
                let w0 = p.wt[wr + 0u];
                let w1 = p.wt[wr + 1u];
                let w2 = p.wt[wr + 2u];
                a0 += w0 * v0.w;
                a1 += w0 * v1.x;
                a2 += w0 * v1.y;
                a3 += w0 * v1.z;
                a4 += w0 * v1.w;
                a5 += w0 * v2.x;
                a6 += w0 * v2.y;
                a7 += w0 * v2.z;
                a0 += w1 * v1.x;
                a1 += w1 * v1.y;
                a2 += w1 * v1.z;
                a3 += w1 * v1.w;
                a4 += w1 * v2.x;
                a5 += w1 * v2.y;
                a6 += w1 * v2.z;
                a7 += w1 * v2.w;
                a0 += w2 * v1.y;
                a1 += w2 * v1.z;
                a2 += w2 * v1.w;
                a3 += w2 * v2.x;
                a4 += w2 * v2.y;
                a5 += w2 * v2.z;
                a6 += w2 * v2.w;
                a7 += w2 * v3.x;
            } else {
                let win = array<f32, 16>(v0.x, v0.y, v0.z, v0.w, v1.x, v1.y, v1.z, v1.w,
                                         v2.x, v2.y, v2.z, v2.w, v3.x, v3.y, v3.z, v3.w);
                for (var kx = 0u; kx < KW; kx++) {
                    let wv = p.wt[wr + kx];
                    let o = 4u - PL + kx;
                    a0 += wv * win[o];
                    a1 += wv * win[o + 1u];
                    a2 += wv * win[o + 2u];
                    a3 += wv * win[o + 3u];
                    a4 += wv * win[o + 4u];
                    a5 += wv * win[o + 5u];
                    a6 += wv * win[o + 6u];
                    a7 += wv * win[o + 7u];
                }
            }
        }
    }
    let base = ((tile.n * p.cout) * p.oh + tile.oy) * p.ow + tile.ox;
    let co = (p.cb0 + tile.block) * 4u;
    store(co, base, tile.ox, vec4<f32>(a0.x, a1.x, a2.x, a3.x), vec4<f32>(a4.x, a5.x, a6.x, a7.x));
    store(co + 1u, base, tile.ox, vec4<f32>(a0.y, a1.y, a2.y, a3.y), vec4<f32>(a4.y, a5.y, a6.y, a7.y));
    store(co + 2u, base, tile.ox, vec4<f32>(a0.z, a1.z, a2.z, a3.z), vec4<f32>(a4.z, a5.z, a6.z, a7.z));
    store(co + 3u, base, tile.ox, vec4<f32>(a0.w, a1.w, a2.w, a3.w), vec4<f32>(a4.w, a5.w, a6.w, a7.w));
}
