// ONNX Where with numpy broadcasting over up to 8 dimensions: out[i] = c[ic] != 0 ? x[ix] : y[iy],
// the input offsets from the output coordinate and per-input strides (0 on broadcast dimensions).
// Bools are 0.0 / 1.0 floats; int64 / bool x and y are exact f32 values.

#include "WhereParams"
#include "common/offsets.wgsl"

@group(0) @binding(0) var<storage, read> c: array<f32>;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<uniform> p: WhereParams;

fn element(i: u32) {
    let o = offsets3(i, p.rank, p.shape, p.c_strides, p.x_strides, p.y_strides);
    out[i] = select(y[o.z], x[o.y], c[o.x] != 0.0);
}

#include "common/elements.wgsl"
