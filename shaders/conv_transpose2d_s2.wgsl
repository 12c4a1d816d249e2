// Transposed 2-D convolution with stride 2 (groups 1, dilation 1, any kernel size, pads and
// output padding), the decoder's 3x3 upsampling. Each invocation computes one 2x2 output quad
// (the 4 stride phases) for 4 output channels. Output pixel oy takes kernel rows ky with
// oy + pt = 2 * iy + ky, so within a phase the parity of ky is fixed: the tap loops step by 2
// from that parity, uniform across the workgroup, with no divisibility tests. Per tap and
// input channel: one input load and one vec4 weight load (uniform); main_k3 (3x3) shares the
// input loads between taps. Deterministic, no barriers.
// Weights prepacked (conv2d_pack.wgsl, TRANSPOSE): wp[cb][ci][ky*KW+kx] = vec4 of 4 output channels.

#include "common/conv.wgsl"
#include "common/grid.wgsl"
@group(0) @binding(1) var<storage, read> wp: array<vec4<f32>>;

// Sum for output pixel (oy, ox), 4 output channels of block cb.
fn pixel(n: u32, cb: u32, oy: u32, ox: u32) -> vec4<f32> {
    var acc = vec4<f32>(0.0);
    if (oy >= p.oh || ox >= p.ow) { return acc; }
    let plane = p.h * p.w;
    let khw = p.kh * p.kw;
    let sy = oy + p.pt;
    let sx = ox + p.pl;
    // ky ascends, so iy descends: skip rows above the input, stop below it.
    for (var ky = sy & 1u; ky < p.kh && ky <= sy; ky += 2u) {
        let iy = (sy - ky) >> 1u;
        if (iy >= p.h) { continue; }
        for (var kx = sx & 1u; kx < p.kw && kx <= sx; kx += 2u) {
            let ix = (sx - kx) >> 1u;
            if (ix >= p.w) { continue; }
            var xi = n * p.cin * plane + iy * p.w + ix;
            var wi = cb * p.cin * khw + ky * p.kw + kx;
            for (var ci = 0u; ci < p.cin; ci++) {
                acc += x[xi] * wp[wi];
                xi += plane;
                wi += khw;
            }
        }
    }
    return acc;
}

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let tile = conv_tile(gid, p.total, p.chunks, p.blocks, WG, (p.ow + 1u) / 2u, (p.oh + 1u) / 2u, 2u, 2u);
    if (!tile.live) { return; }
    put(tile.n, tile.block, tile.oy, tile.ox, pixel(tile.n, tile.block, tile.oy, tile.ox));
    put(tile.n, tile.block, tile.oy, tile.ox + 1u, pixel(tile.n, tile.block, tile.oy, tile.ox + 1u));
    put(tile.n, tile.block, tile.oy + 1u, tile.ox, pixel(tile.n, tile.block, tile.oy + 1u, tile.ox));
    put(tile.n, tile.block, tile.oy + 1u, tile.ox + 1u, pixel(tile.n, tile.block, tile.oy + 1u, tile.ox + 1u));
}

// 3x3 kernels: the quad's 4 phases read a 2x2 input window per input channel (rows top, top+1,
// columns left, left+1), so 4 input loads feed the 9 taps. Output row 2*qy + dy takes window row
// r through ky = dy + EY - 2r (EY = 2 for even pt, 1 for odd); EY, EX are overrides, so the
// 7 impossible (phase, window cell) pairs fold away at pipeline creation.
override EY: u32 = 2u;
override EX: u32 = 2u;

fn tap(e: u32, d: u32, r: u32) -> bool {
    let k = i32(d + e) - 2 * i32(r);
    return k >= 0 && k < 3;
}

fn widx(dy: u32, dx: u32, r: u32, c: u32) -> u32 {
    return u32(i32(dy + EY) - 2 * i32(r)) * 3u + u32(i32(dx + EX) - 2 * i32(c));
}

@compute @workgroup_size(WG) fn main_k3(gid: Grid) {
    let tile = conv_tile(gid, p.total, p.chunks, p.blocks, WG, (p.ow + 1u) / 2u, (p.oh + 1u) / 2u, 2u, 2u);
    if (!tile.live) { return; }
    // Window origin: (tile.oy + pt - EY) / 2, exact since EY has the parity of tile.oy + pt.
    let top = (i32(tile.oy + p.pt) - i32(EY)) / 2;
    let left = (i32(tile.ox + p.pl) - i32(EX)) / 2;
    // Window cells outside the input read a clamped pixel and count as zero.
    let y0 = u32(clamp(top, 0, i32(p.h) - 1));
    let y1 = u32(clamp(top + 1, 0, i32(p.h) - 1));
    let x0 = u32(clamp(left, 0, i32(p.w) - 1));
    let x1 = u32(clamp(left + 1, 0, i32(p.w) - 1));
    let my0 = top >= 0 && top < i32(p.h);
    let my1 = top + 1 >= 0 && top + 1 < i32(p.h);
    let mx0 = left >= 0 && left < i32(p.w);
    let mx1 = left + 1 >= 0 && left + 1 < i32(p.w);
    let m00 = my0 && mx0;
    let m01 = my0 && mx1;
    let m10 = my1 && mx0;
    let m11 = my1 && mx1;
    let plane = p.h * p.w;
    let base = tile.n * p.cin * plane;
    var i00 = base + y0 * p.w + x0;
    var i01 = base + y0 * p.w + x1;
    var i10 = base + y1 * p.w + x0;
    var i11 = base + y1 * p.w + x1;
    var a00 = vec4<f32>(0.0);
    var a01 = vec4<f32>(0.0);
    var a10 = vec4<f32>(0.0);
    var a11 = vec4<f32>(0.0);
    var wi = tile.block * p.cin * 9u;
    for (var ci = 0u; ci < p.cin; ci++) {
        let v00 = select(0.0, x[i00], m00);
        let v01 = select(0.0, x[i01], m01);
        let v10 = select(0.0, x[i10], m10);
        let v11 = select(0.0, x[i11], m11);
        if (tap(EY, 0u, 0u) && tap(EX, 0u, 0u)) { a00 += v00 * wp[wi + widx(0u, 0u, 0u, 0u)]; }
        if (tap(EY, 0u, 0u) && tap(EX, 0u, 1u)) { a00 += v01 * wp[wi + widx(0u, 0u, 0u, 1u)]; }
        if (tap(EY, 0u, 1u) && tap(EX, 0u, 0u)) { a00 += v10 * wp[wi + widx(0u, 0u, 1u, 0u)]; }
        if (tap(EY, 0u, 1u) && tap(EX, 0u, 1u)) { a00 += v11 * wp[wi + widx(0u, 0u, 1u, 1u)]; }
        if (tap(EY, 0u, 0u) && tap(EX, 1u, 0u)) { a01 += v00 * wp[wi + widx(0u, 1u, 0u, 0u)]; }
        if (tap(EY, 0u, 0u) && tap(EX, 1u, 1u)) { a01 += v01 * wp[wi + widx(0u, 1u, 0u, 1u)]; }
        if (tap(EY, 0u, 1u) && tap(EX, 1u, 0u)) { a01 += v10 * wp[wi + widx(0u, 1u, 1u, 0u)]; }
        if (tap(EY, 0u, 1u) && tap(EX, 1u, 1u)) { a01 += v11 * wp[wi + widx(0u, 1u, 1u, 1u)]; }
        if (tap(EY, 1u, 0u) && tap(EX, 0u, 0u)) { a10 += v00 * wp[wi + widx(1u, 0u, 0u, 0u)]; }
        if (tap(EY, 1u, 0u) && tap(EX, 0u, 1u)) { a10 += v01 * wp[wi + widx(1u, 0u, 0u, 1u)]; }
        if (tap(EY, 1u, 1u) && tap(EX, 0u, 0u)) { a10 += v10 * wp[wi + widx(1u, 0u, 1u, 0u)]; }
        if (tap(EY, 1u, 1u) && tap(EX, 0u, 1u)) { a10 += v11 * wp[wi + widx(1u, 0u, 1u, 1u)]; }
        if (tap(EY, 1u, 0u) && tap(EX, 1u, 0u)) { a11 += v00 * wp[wi + widx(1u, 1u, 0u, 0u)]; }
        if (tap(EY, 1u, 0u) && tap(EX, 1u, 1u)) { a11 += v01 * wp[wi + widx(1u, 1u, 0u, 1u)]; }
        if (tap(EY, 1u, 1u) && tap(EX, 1u, 0u)) { a11 += v10 * wp[wi + widx(1u, 1u, 1u, 0u)]; }
        if (tap(EY, 1u, 1u) && tap(EX, 1u, 1u)) { a11 += v11 * wp[wi + widx(1u, 1u, 1u, 1u)]; }
        i00 += plane;
        i01 += plane;
        i10 += plane;
        i11 += plane;
        wi += 9u;
    }
    put(tile.n, tile.block, tile.oy, tile.ox, a00);
    put(tile.n, tile.block, tile.oy, tile.ox + 1u, a01);
    put(tile.n, tile.block, tile.oy + 1u, tile.ox, a10);
    put(tile.n, tile.block, tile.oy + 1u, tile.ox + 1u, a11);
}
