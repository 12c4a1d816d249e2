// The generated uniform-weight conv kernels' (ops/conv_gen.rs) uniform block, bindings, store
// epilogue and zero-padded vec4 row loader. The includer includes common/epilogue.wgsl with
// `alias act_t = vec4<f32>;` (vec4 stores) or `f32` (scalar stores: the grouped kernels on
// rows of OW % 4 != 0); the input is read as vec4s either way.
#include "Row8Uniform"

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> bias: array<f32>;
@group(0) @binding(2) var<storage, read> r: array<act_t>;
@group(0) @binding(3) var<storage, read_write> y: array<act_t>;
@group(0) @binding(4) var<uniform> p: Row8Uniform;

// Bias, residual and activation of the output element (vec4 or scalar) at index i; stored
// when in range.
fn put(i: u32, ok: bool, v: act_t, bv: f32) {
    if (!ok) { return; }
    y[i] = epilogue(v + act_t(bv), i);
}

// The vec4 at column block cb of input row iy (both wrap when negative), zero outside.
fn ldv(plane: u32, iy: u32, cb: u32, w4: u32) -> vec4<f32> {
    let ok = cb < w4 && iy < p.h;
    return select(vec4<f32>(0.0), x[plane + min(iy, p.h - 1u) * w4 + min(cb, w4 - 1u)], ok);
}
