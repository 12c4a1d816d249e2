// Einsum of one or two operands: out[o] = sum over the summed labels s of a[.] * b[.], each
// operand read at (its strides over the output labels) . o + (its strides over the summed
// labels) . s (stride 0 where it lacks a label or broadcasts it; a repeated letter's strides add
// up: a diagonal). TWO = 0: one operand (b is bound but never read).

override TWO: u32 = 1u;

#include "EinsumParams"
#include "common/offsets.wgsl"

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<uniform> p: EinsumParams;

fn element(i: u32) {
    // (the third stride array repeats b's: offsets3 decodes the index once for both operands)
    let io = offsets3(i, p.rank, p.out_shape, p.a_out, p.b_out, p.b_out);
    var acc = 0.0;
    for (var j = 0u; j < p.n_sum; j++) {
        let js = io + offsets3(j, p.sum_rank, p.sum_shape, p.a_sum, p.b_sum, p.b_sum);
        var v = a[js.x];
        if (TWO != 0u) { v = v * b[js.y]; }
        acc = acc + v;
    }
    out[i] = acc;
}

#include "common/elements.wgsl"
