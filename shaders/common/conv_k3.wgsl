// The generated uniform-weight conv kernels' (ops/conv_gen.rs) uniform block, bindings, store
// epilogue and zero-padded vec4 row loader. The includer includes common/epilogue.wgsl with
// `alias act_t = vec4<f32>;` (vec4 stores) or `f32` (scalar stores: the grouped kernels on
// rows of OW % 4 != 0), and the input's element type with `alias in_t = vec4<f32>;` (rows of
// W % 4 == 0, read as vec4 blocks) or `f32` (the grouped kernels on other widths).
#include "Row8Uniform"

@group(0) @binding(0) var<storage, read> x: array<in_t>;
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

// The element (vec4 block or scalar) at column cb of input row iy of a plane whose rows are
// w4 elements long (cb and iy wrap when negative), zero outside.
fn ldv(plane: u32, iy: u32, cb: u32, w4: u32) -> in_t {
    let ok = cb < w4 && iy < p.h;
    return select(in_t(0.0), x[plane + min(iy, p.h - 1u) * w4 + min(cb, w4 - 1u)], ok);
}
