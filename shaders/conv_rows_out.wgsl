// The last step of an im2col conv (ops/conv_im2col.rs): the product t[(n, pixel), co] (bias
// added) to y[n, co, pixel] with the conv epilogue (activation, residual before or after it).
// One invocation per 4 output channels of one pixel, pixels fastest: a lane's 4 loads share a
// cache line of t, and the lanes' stores run along output rows.

alias act_t = f32;
#include "ConvRowsParams"
#include "common/epilogue.wgsl"

@group(0) @binding(0) var<storage, read> t: array<f32>;
@group(0) @binding(1) var<storage, read> r: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: ConvRowsParams;

// i over (n, channel block of 4, pixel); p.n counts them.
fn element(i: u32) {
    let px = i % p.m;
    let nb = i / p.m;
    let cb = nb % p.cb;
    let n = nb / p.cb;
    let src = (n * p.m + px) * p.cout;
    for (var j = 0u; j < 4u; j++) {
        let co = cb * 4u + j;
        if (co < p.cout) {
            let o = (n * p.cout + co) * p.m + px;
            y[o] = epilogue(t[src + co], o);
        }
    }
}

#include "common/elements.wgsl"
