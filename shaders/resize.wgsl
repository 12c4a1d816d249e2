// Resize (nearest / linear / cubic, any coordinate transformation mode). The coordinate mapping
// is precomputed per dimension on the CPU: for output coordinate c of dim k, entry
// off[k] + c of `idx` / `wts` holds up to 4 source indices and weights (count[k] of them are
// used: 1 nearest or not resized, 2 linear, 4 cubic); idx.x < 0 marks an extrapolated
// (tf_crop_and_resize) cell. Each output sums prod(count) weighted input elements.

#include "ResizeParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> idx: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> wts: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: ResizeParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n) { return; }
    var entry: array<u32, 8>;
    var rem = i;
    var total = 1u;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let s = p.out_shape[k / 4][k % 4];
        entry[k] = p.offsets[k / 4][k % 4] + rem % s;
        rem = rem / s;
        if (idx[entry[k]].x < 0.0) {
            y[i] = p.extrapolation;
            return;
        }
        total = total * p.counts[k / 4][k % 4];
    }
    var acc = 0.0;
    for (var t = 0u; t < total; t = t + 1u) {
        var q = t;
        var w = 1.0;
        var off = 0u;
        for (var k = 0u; k < p.rank; k = k + 1u) {
            let c = p.counts[k / 4u][k % 4u];
            let j = q % c;
            q = q / c;
            w = w * wts[entry[k]][j];
            off = off + u32(idx[entry[k]][j]) * p.in_strides[k / 4u][k % 4u];
        }
        if (w != 0.0) {
            acc = acc + w * x[off];
        }
    }
    y[i] = acc;
}
