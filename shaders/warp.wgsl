// Sampling a feature map at computed positions: the IPM warp (positions from a per-batch
// homography) and ONNX GridSample (positions from a grid tensor). Semantics follow
// torch.nn.functional.grid_sample exactly (unnormalize, padding applied to the continuous
// coordinate, round-half-to-even for nearest, bicubic with A = -0.75 and padding per tap).
//
// One invocation per output cell (b, row, col): positions and weights are computed once and
// reused for every channel; no workgroup memory, no barriers (fast on lavapipe too).
//
// SOURCE 0: coords = homographies [Bh, 3, 3] row-major; output cell (col, row) has normalized
//           position x = (2 col + 1) / Wo - 1 (ALIGN 0) or 2 col / (Wo - 1) - 1 (ALIGN 1), same
//           for y; p = H [x, y, 1]; p.z <= 0 reads 0 (behind the camera); else (p.x, p.y) / p.z.
// SOURCE 1: coords = grid [N, Ho, Wo, 2] holding (x, y) normalized positions.
// MODE 0 bilinear, 1 nearest, 2 bicubic.  PAD 0 zeros, 1 border, 2 reflection.

override SOURCE: u32 = 0u;
override MODE: u32 = 0u;
override PAD: u32 = 0u;
override ALIGN: u32 = 0u;

#include "WarpParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> coords: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: WarpParams;

fn out_coord(i: u32, size: u32) -> f32 {
    if (ALIGN == 1u) {
        if (size <= 1u) { return 0.0; }
        return 2.0 * f32(i) / f32(size - 1u) - 1.0;
    }
    return (2.0 * f32(i) + 1.0) / f32(size) - 1.0;
}

fn unnormalize(v: f32, size: u32) -> f32 {
    if (ALIGN == 1u) {
        return ((v + 1.0) / 2.0) * f32(size - 1u);
    }
    return ((v + 1.0) * f32(size) - 1.0) / 2.0;
}

fn reflect(v: f32, twice_low: f32, twice_high: f32) -> f32 {
    if (twice_low == twice_high) { return 0.0; }
    let lo = twice_low / 2.0;
    let span = (twice_high - twice_low) / 2.0;
    let a = abs(v - lo);
    let extra = a - span * floor(a / span); // fmod for a >= 0
    let flips = floor(a / span);
    if (flips - 2.0 * floor(flips / 2.0) == 0.0) {
        return extra + lo;
    }
    return span - extra + lo;
}

// Padding applied to a continuous source coordinate (torch compute_coordinates).
fn pad_coord(v: f32, size: u32) -> f32 {
    if (PAD == 1u) {
        return clamp(v, 0.0, f32(size - 1u));
    }
    if (PAD == 2u) {
        var r: f32;
        if (ALIGN == 1u) {
            r = reflect(v, 0.0, 2.0 * f32(size - 1u));
        } else {
            r = reflect(v, -1.0, 2.0 * f32(size) - 1.0);
        }
        return clamp(r, 0.0, f32(size - 1u));
    }
    return v;
}

// Integer index of an in-range coordinate, or -1 (checked in float so huge or NaN values never
// reach an integer conversion).
fn index_of(v: f32, size: u32) -> i32 {
    if (v >= 0.0 && v <= f32(size - 1u)) {
        return i32(v);
    }
    return -1;
}

fn cubic1(t: f32) -> f32 {
    let a = -0.75;
    return ((a + 2.0) * t - (a + 3.0)) * t * t + 1.0;
}

fn cubic2(t: f32) -> f32 {
    let a = -0.75;
    return ((a * t - 5.0 * a) * t + 8.0 * a) * t - 4.0 * a;
}

fn cubic_coeffs(t: f32) -> vec4<f32> {
    return vec4<f32>(cubic2(t + 1.0), cubic1(t), cubic1(1.0 - t), cubic2(2.0 - t));
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.total) { return; }
    let plane_out = p.ho * p.wo;
    let b = i / plane_out;
    let pix = i - b * plane_out;
    let row = pix / p.wo;
    let col = pix - row * p.wo;
    let plane_in = p.hi * p.wi;
    let in_base = b * p.c * plane_in;
    let out_base = b * p.c * plane_out + pix;

    var u: f32;
    var v: f32;
    if (SOURCE == 0u) {
        let gx = out_coord(col, p.wo);
        let gy = out_coord(row, p.ho);
        let h = b * p.h_stride;
        let pz = coords[h + 6u] * gx + coords[h + 7u] * gy + coords[h + 8u];
        if (!(pz > 0.0)) {
            for (var c = 0u; c < p.c; c++) {
                y[out_base + c * plane_out] = 0.0;
            }
            return;
        }
        u = (coords[h + 0u] * gx + coords[h + 1u] * gy + coords[h + 2u]) / pz;
        v = (coords[h + 3u] * gx + coords[h + 4u] * gy + coords[h + 5u]) / pz;
    } else {
        u = coords[2u * i];
        v = coords[2u * i + 1u];
    }
    let ix = unnormalize(u, p.wi);
    let iy = unnormalize(v, p.hi);

    if (MODE == 1u) {
        let xi = index_of(round(pad_coord(ix, p.wi)), p.wi);
        let yi = index_of(round(pad_coord(iy, p.hi)), p.hi);
        let ok = xi >= 0 && yi >= 0;
        let off = u32(max(yi, 0)) * p.wi + u32(max(xi, 0));
        for (var c = 0u; c < p.c; c++) {
            var val = 0.0;
            if (ok) { val = x[in_base + c * plane_in + off]; }
            y[out_base + c * plane_out] = val;
        }
        return;
    }

    if (MODE == 2u) {
        let x0 = floor(ix);
        let y0 = floor(iy);
        let cx = cubic_coeffs(ix - x0);
        let cy = cubic_coeffs(iy - y0);
        var xs: array<i32, 4>;
        var ys: array<i32, 4>;
        for (var k = 0; k < 4; k++) {
            xs[k] = index_of(pad_coord(x0 - 1.0 + f32(k), p.wi), p.wi);
            ys[k] = index_of(pad_coord(y0 - 1.0 + f32(k), p.hi), p.hi);
        }
        for (var c = 0u; c < p.c; c++) {
            let base = in_base + c * plane_in;
            var rows: array<f32, 4>;
            for (var r = 0; r < 4; r++) {
                var t = vec4<f32>(0.0);
                if (ys[r] >= 0) {
                    let rb = base + u32(ys[r]) * p.wi;
                    for (var k = 0; k < 4; k++) {
                        if (xs[k] >= 0) { t[k] = x[rb + u32(xs[k])]; }
                    }
                }
                rows[r] = t[0] * cx[0] + t[1] * cx[1] + t[2] * cx[2] + t[3] * cx[3];
            }
            y[out_base + c * plane_out] = rows[0] * cy[0] + rows[1] * cy[1] + rows[2] * cy[2] + rows[3] * cy[3];
        }
        return;
    }

    // Bilinear: corner weights as torch writes them, each corner zeroed when outside.
    let sx = pad_coord(ix, p.wi);
    let sy = pad_coord(iy, p.hi);
    let x0 = floor(sx);
    let y0 = floor(sy);
    let x1 = x0 + 1.0;
    let y1 = y0 + 1.0;
    let w00 = (x1 - sx) * (y1 - sy);
    let w01 = (sx - x0) * (y1 - sy);
    let w10 = (x1 - sx) * (sy - y0);
    let w11 = (sx - x0) * (sy - y0);
    let xa = index_of(x0, p.wi);
    let xb = index_of(x1, p.wi);
    let ya = index_of(y0, p.hi);
    let yb = index_of(y1, p.hi);
    for (var c = 0u; c < p.c; c++) {
        let base = in_base + c * plane_in;
        var acc = 0.0;
        if (ya >= 0) {
            let rb = base + u32(ya) * p.wi;
            if (xa >= 0) { acc += w00 * x[rb + u32(xa)]; }
            if (xb >= 0) { acc += w01 * x[rb + u32(xb)]; }
        }
        if (yb >= 0) {
            let rb = base + u32(yb) * p.wi;
            if (xa >= 0) { acc += w10 * x[rb + u32(xa)]; }
            if (xb >= 0) { acc += w11 * x[rb + u32(xb)]; }
        }
        y[out_base + c * plane_out] = acc;
    }
}
