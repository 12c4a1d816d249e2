// Shared by the scalar-output conv kernels (conv2d_direct / _grouped / _tiled and
// conv_transpose2d_direct / _k2s2 / _s2): the fused epilogue, the parameters, the bindings other
// than the weights (binding 1, the includer's: `wt` scalars or prepacked `wp` vec4s) and the
// stores.
alias act_t = f32;
#include "common/epilogue.wgsl"
override WG: u32 = 64u;

#include "ConvParams"

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read> r: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<uniform> p: ConvParams;

// x at (row base, column ix), 0 outside [0, w) (ix wraps for negative columns).
fn ld(row: u32, ix: u32) -> f32 {
    return select(0.0, x[row + min(ix, p.w - 1u)], ix < p.w);
}

// Output channel co's 4 consecutive pixels ox .. ox + 3 at y[base ..] (those inside the row),
// with the bias b.
fn put_row4(base: u32, ox: u32, acc: vec4<f32>, b: f32) {
    if (ox < p.ow) { y[base] = epilogue(acc.x + b, base); }
    if (ox + 1u < p.ow) { y[base + 1u] = epilogue(acc.y + b, base + 1u); }
    if (ox + 2u < p.ow) { y[base + 2u] = epilogue(acc.z + b, base + 2u); }
    if (ox + 3u < p.ow) { y[base + 3u] = epilogue(acc.w + b, base + 3u); }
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

