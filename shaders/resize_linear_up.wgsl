// Resize fast path: bilinear upscale of the two trailing dims by an integer factor S (2, 4, 8
// or 16) with half-pixel centres and clamped edges (ONNX half_pixel / pytorch_half_pixel,
// PyTorch's interpolate(scale_factor=S or size=S x, mode="bilinear", align_corners=False);
// SegFormer's decoder upsamples by 2, 4 and 8; DeepLabV3 by 16). Along each dim output S i + r
// reads (-f) x[i-1] + (1+f) x[i] where f = (r + 0.5) / S - 0.5 < 0, else (1-f) x[i] + f x[i+1],
// indices clamped: the sums of the op's tap tables, which the op checks before taking this
// path. Each invocation takes one vec4 of an input row and writes the S x S vec4s of output it
// becomes, from the vec4s at, before and after it in the rows above, at and below: 9
// contiguous vec4 loads per 16 S^2 outputs instead of the plane kernel's 4 gathers per output.
// S is a pipeline constant, so the loops unroll and every index below is a constant.

override S: u32 = 2u;

#include "Double2xParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> p: Double2xParams;

// The offset of phase r between the two taps: negative reads the lower neighbour.
fn phase(r: u32) -> f32 {
    return (f32(r) + 0.5) / f32(S) - 0.5;
}

// The pixels left and right of vec4 q (its value c) of the input row starting at `base`,
// clamped to the row (the loads stay in bounds at both ends).
fn ends(base: u32, q: u32, c: vec4<f32>) -> vec2<f32> {
    let l = select(x[base + max(q, 1u) - 1u].w, c.x, q == 0u);
    let n = select(x[base + min(q + 1u, p.w4 - 1u)].x, c.w, q + 1u == p.w4);
    return vec2<f32>(l, n);
}

// The 6 pixels of input row r around its vec4 q: the left neighbour, the vec4, the right
// neighbour (`ends`).
fn row_px(r: u32, q: u32) -> array<f32, 6> {
    let base = r * p.w4;
    let c = x[base + q];
    let e = ends(base, q, c);
    return array<f32, 6>(e.x, c.x, c.y, c.z, c.w, e.y);
}

// Horizontal output vec4 m (of the S the vec4 becomes) from its row's pixels `px`.
fn h_out(px: array<f32, 6>, m: u32) -> vec4<f32> {
    var v = vec4<f32>(0.0);
    for (var e = 0u; e < 4u; e++) {
        let t = 4u * m + e;
        let j = t / S + 1u; // px index of input pixel t / S
        let f = phase(t % S);
        if (f < 0.0) {
            v[e] = -f * px[j - 1u] + (1.0 + f) * px[j];
        } else {
            v[e] = (1.0 - f) * px[j] + f * px[j + 1u];
        }
    }
    return v;
}

// One input row's 4 S horizontal outputs around its vec4 q, as S vec4s (S <= 4).
fn row_up(r: u32, q: u32) -> array<vec4<f32>, 8> {
    let px = row_px(r, q);
    var out: array<vec4<f32>, 8>;
    for (var m = 0u; m < S; m++) {
        out[m] = h_out(px, m);
    }
    return out;
}

// Output vec4 m of the S / 4 that input pixel c (neighbours l, n) becomes along its row, for
// S >= 4 (main_rows): its 4 phases in one vector (the same sums as `h_out`'s, component by
// component).
fn h_run(l: f32, c: f32, n: f32, m: u32) -> vec4<f32> {
    let t = f32(4u * m);
    let f = (vec4<f32>(t, t + 1.0, t + 2.0, t + 3.0) + 0.5) / f32(S) - 0.5;
    return select((1.0 - f) * c + f * n, -f * l + (1.0 + f) * c, f < vec4<f32>(0.0));
}

// Output vec4 m of input row `px`'s (row_px) pixel k, as `h_run`.
fn h_pix(px: vec4<f32>, l: f32, n: f32, k: u32, m: u32) -> vec4<f32> {
    let left = select(px[max(k, 1u) - 1u], l, k == 0u);
    let right = select(px[min(k + 1u, 3u)], n, k == 3u);
    return h_run(left, px[k], right, m);
}

// S >= 8: one output row of the S x S block per invocation, from the two input rows it
// blends, one vector per output vec4 (the S x S vec4s of three rows as `main` keeps them do
// not stay in registers: with arrays of 16, S = 8 ran 8x slower on llvmpipe; at S = 8 this
// entry is 2x `main`, at S = 4 no faster).
@compute @workgroup_size(64) fn main_rows(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n4 * S) { return; }
    let rr = i % S;
    let q = (i / S) % p.w4;
    let row = i / S / p.w4; // plane * in_h + iy
    let iy = row % p.in_h;
    let f = phase(rr);
    // The row blended with this one: above for f < 0, else below, clamped in the plane.
    let other = select(select(row + 1u, row, iy + 1u == p.in_h), select(row - 1u, row, iy == 0u), f < 0.0);
    let b0 = row * p.w4;
    let b1 = other * p.w4;
    let ca = x[b0 + q];
    let ea = ends(b0, q, ca);
    let cb = x[b1 + q];
    let eb = ends(b1, q, cb);
    let o = (S * row + rr) * (S * p.w4) + S * q;
    for (var k = 0u; k < 4u; k++) {
        for (var m = 0u; m < S / 4u; m++) {
            let at = h_pix(ca, ea.x, ea.y, k, m);
            let ot = h_pix(cb, eb.x, eb.y, k, m);
            y[o + k * (S / 4u) + m] = select((1.0 - f) * at + f * ot, -f * ot + (1.0 + f) * at, f < 0.0);
        }
    }
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n4) { return; }
    let q = i % p.w4;
    let row = i / p.w4; // plane * in_h + iy
    let iy = row % p.in_h;
    let above = row_up(select(row - 1u, row, iy == 0u), q);
    let at = row_up(row, q);
    let below = row_up(select(row + 1u, row, iy + 1u == p.in_h), q);
    // output rows S row + rr (same plane: out_h = S in_h), each S w4 vec4s long
    for (var rr = 0u; rr < S; rr++) {
        let f = phase(rr);
        let o = (S * row + rr) * (S * p.w4) + S * q;
        for (var m = 0u; m < S; m++) {
            if (f < 0.0) {
                y[o + m] = -f * above[m] + (1.0 + f) * at[m];
            } else {
                y[o + m] = (1.0 - f) * at[m] + f * below[m];
            }
        }
    }
}
