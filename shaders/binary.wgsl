// Elementwise binary ops with numpy broadcasting over up to 8 dimensions:
// out[i] = a[ia] op b[ib], where ia, ib come from the output coordinate and per-input strides
// (stride 0 on broadcast dimensions). OP: the function's code in common/binary_fns.wgsl.

// Each invocation computes RUN consecutive elements of the last axis (RUN divides its size), so
// the coordinate decode (an integer division per axis, scalar per lane on a CPU) is paid once
// per run.

override OP: u32 = 0u;
override RUN: u32 = 1u;

#include "BinaryParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<uniform> p: BinaryParams;

#include "common/binary_fns.wgsl"

fn combine(x: f32, y: f32) -> f32 {
    return binary_fn(OP, x, y);
}

@compute @workgroup_size(256) fn main(gid: Grid) {
    let inv = flat(gid, 256u);
    if (inv >= p.n) { return; }
    let i = inv * RUN;
    var rem = i;
    var ia = 0u;
    var ib = 0u;
    for (var d = i32(p.rank) - 1; d >= 0; d = d - 1) {
        let du = u32(d);
        let dim = p.shape[du / 4u][du % 4u];
        let c = rem % dim;
        rem = rem / dim;
        ia = ia + c * p.a_strides[du / 4u][du % 4u];
        ib = ib + c * p.b_strides[du / 4u][du % 4u];
    }
    let last = p.rank - 1u;
    let sa = p.a_strides[last / 4u][last % 4u];
    let sb = p.b_strides[last / 4u][last % 4u];
    for (var j = 0u; j < RUN; j++) {
        out[i + j] = combine(a[ia + j * sa], b[ib + j * sb]);
    }
}

// The vec4 entry, for two operands of the output's own shape (no broadcast) and whole vec4s:
// 4 vec4s per invocation, no coordinate decode (on lavapipe a storage access is a per-lane loop
// whatever its width). p.n counts vec4s here. Only this entry uses a4 / b4 / out4.
@group(0) @binding(0) var<storage, read> a4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> b4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

@compute @workgroup_size(16) fn main_v4(gid: Grid) {
    let i4 = (flat(gid, 16u)) * 4u;
    for (var k = 0u; k < 4u; k++) {
        if (i4 + k < p.n) {
            let x = a4[i4 + k];
            let y = b4[i4 + k];
            out4[i4 + k] = vec4<f32>(combine(x.x, y.x), combine(x.y, y.y), combine(x.z, y.z),
                                     combine(x.w, y.w));
        }
    }
}
