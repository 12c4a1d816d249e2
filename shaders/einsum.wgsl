// Einsum of one or two operands: out[o] = sum over the summed labels s of a[.] * b[.], each
// operand read at (its strides over the output labels) . o + (its strides over the summed
// labels) . s (stride 0 where it lacks a label or broadcasts it; a repeated letter's strides add
// up: a diagonal). TWO = 0: one operand (b is bound but never read).

override TWO: u32 = 1u;

#include "EinsumParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<uniform> p: EinsumParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    var rem = i;
    var ia = 0u;
    var ib = 0u;
    for (var d = i32(p.rank) - 1; d >= 0; d = d - 1) {
        let du = u32(d);
        let dim = p.out_shape[du / 4u][du % 4u];
        let c = rem % dim;
        rem = rem / dim;
        ia = ia + c * p.a_out[du / 4u][du % 4u];
        ib = ib + c * p.b_out[du / 4u][du % 4u];
    }
    var acc = 0.0;
    for (var j = 0u; j < p.n_sum; j++) {
        var r = j;
        var ja = ia;
        var jb = ib;
        for (var d = i32(p.sum_rank) - 1; d >= 0; d = d - 1) {
            let du = u32(d);
            let dim = p.sum_shape[du / 4u][du % 4u];
            let c = r % dim;
            r = r / dim;
            ja = ja + c * p.a_sum[du / 4u][du % 4u];
            jb = jb + c * p.b_sum[du / 4u][du % 4u];
        }
        var v = a[ja];
        if (TWO != 0u) { v = v * b[jb]; }
        acc = acc + v;
    }
    out[i] = acc;
}
