// Mean over a set of axes. The input is viewed as `shape` (full rank); kept axes index the
// output, reduced axes (red_shape > 1 there, kept axes 1) are summed in a loop per output.

#include "ReduceParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: ReduceParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.n) { return; }
    var rem = i;
    var base = 0u;
    for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
        let s = p.out_shape[k / 4][k % 4];
        base = base + (rem % s) * p.strides[k / 4][k % 4];
        rem = rem / s;
    }
    var acc = 0.0;
    for (var r = 0u; r < p.count; r = r + 1u) {
        var q = r;
        var off = base;
        for (var k = i32(p.rank) - 1; k >= 0; k = k - 1) {
            let s = p.red_shape[k / 4][k % 4];
            off = off + (q % s) * p.strides[k / 4][k % 4];
            q = q / s;
        }
        acc = acc + x[off];
    }
    y[i] = acc / f32(p.count);
}
