// ONNX Where with numpy broadcasting over up to 8 dimensions: out[i] = c[ic] != 0 ? x[ix] : y[iy],
// the input offsets from the output coordinate and per-input strides (0 on broadcast dimensions).
// Bools are 0.0 / 1.0 floats; int64 / bool x and y are exact f32 values.

#include "WhereParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> c: array<f32>;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<uniform> p: WhereParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    var rem = i;
    var ic = 0u;
    var ix = 0u;
    var iy = 0u;
    for (var d = i32(p.rank) - 1; d >= 0; d = d - 1) {
        let du = u32(d);
        let dim = p.shape[du / 4u][du % 4u];
        let k = rem % dim;
        rem = rem / dim;
        ic = ic + k * p.c_strides[du / 4u][du % 4u];
        ix = ix + k * p.x_strides[du / 4u][du % 4u];
        iy = iy + k * p.y_strides[du / 4u][du % 4u];
    }
    out[i] = select(y[iy], x[ix], c[ic] != 0.0);
}
