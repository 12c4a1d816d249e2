// Transposed 2-D convolution (ONNX ConvTranspose), NCHW, gather form: each invocation computes
// one output element by summing the inputs that contribute to it, so the result is
// deterministic and needs no atomics or barriers. Any kernel, stride, dilation, padding,
// output padding and group count.
// Output pixel oy receives input row iy through kernel row ky when oy + pt = iy * sh + ky * dh.
// Bindings: x [N, Cin, H, W], w [Cin, Cout/groups, KH, KW], bias [Cout] (zeros when absent),
// r (residual, output shape; bound to x and unread when RES == 0), y [N, Cout, OH, OW].

#include "common/conv_direct.wgsl"
#include "common/grid.wgsl"
@group(0) @binding(1) var<storage, read> wt: array<f32>;

// The sum for output (n, co, oy, ox), before the bias.
fn sum(n: u32, co: u32, oy: u32, ox: u32) -> f32 {
    let g = co / p.cout_g;
    let cog = co % p.cout_g;
    var acc = 0.0;
    for (var ky = 0u; ky < p.kh; ky++) {
        let ty = i32(oy + p.pt) - i32(ky * p.dh);
        if (ty < 0 || ty % i32(p.sh) != 0) { continue; }
        let iy = u32(ty) / p.sh;
        if (iy >= p.h) { continue; }
        for (var kx = 0u; kx < p.kw; kx++) {
            let tx = i32(ox + p.pl) - i32(kx * p.dw);
            if (tx < 0 || tx % i32(p.sw) != 0) { continue; }
            let ix = u32(tx) / p.sw;
            if (ix >= p.w) { continue; }
            for (var c = 0u; c < p.cin_g; c++) {
                let ci = g * p.cin_g + c;
                acc += x[((n * p.cin + ci) * p.h + iy) * p.w + ix]
                     * wt[((ci * p.cout_g + cog) * p.kh + ky) * p.kw + kx];
            }
        }
    }
    return acc;
}
