// The last step of an im2col conv (ops/conv_im2col.rs): the product t[(n, pixel), co] (bias
// added) to y[n, co, pixel] with the conv epilogue (activation, residual before or after it).
// One invocation per output element.

alias act_t = f32;
#include "ConvRowsParams"
#include "common/epilogue.wgsl"

@group(0) @binding(0) var<storage, read> t: array<f32>;
@group(0) @binding(1) var<storage, read> r: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: ConvRowsParams;

fn element(i: u32) {
    let px = i % p.m;
    let nc = i / p.m;
    let co = nc % p.cout;
    let n = nc / p.cout;
    y[i] = epilogue(t[(n * p.m + px) * p.cout + co], i);
}

#include "common/elements.wgsl"
