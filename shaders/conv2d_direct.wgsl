// Direct 2-D convolution, NCHW, one output element per invocation: the generic fallback for any
// kernel size, stride, dilation, asymmetric padding and group count (the reference kernel the
// register-tiled variants are measured against).
// Bindings: x [N, Cin, H, W], w [Cout, Cin/groups, KH, KW], bias [Cout] (zeros when the op has
// none), r (residual, output shape; bound to x and never read when RES == 0), y [N, Cout, OH, OW].

#include "common/conv_direct.wgsl"
#include "common/grid.wgsl"
@group(0) @binding(1) var<storage, read> wt: array<f32>;

// The sum for output (n, co, oy, ox), before the bias.
fn sum(n: u32, co: u32, oy: u32, ox: u32) -> f32 {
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
    return acc;
}
