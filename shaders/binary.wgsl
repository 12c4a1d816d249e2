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

// The offsets into a and b of output element i: the coordinate decoded once, last axis first.
fn offsets(i: u32) -> vec2<u32> {
    var rem = i;
    var o = vec2<u32>(0u);
    for (var d = i32(p.rank) - 1; d >= 0; d = d - 1) {
        let du = u32(d);
        let dim = p.shape[du / 4u][du % 4u];
        let c = rem % dim;
        rem = rem / dim;
        o = o + c * vec2<u32>(p.a_strides[du / 4u][du % 4u], p.b_strides[du / 4u][du % 4u]);
    }
    return o;
}

@compute @workgroup_size(256) fn main(gid: Grid) {
    let inv = flat(gid, 256u);
    if (inv >= p.n) { return; }
    let i = inv * RUN;
    let o = offsets(i);
    let last = p.rank - 1u;
    let sa = p.a_strides[last / 4u][last % 4u];
    let sb = p.b_strides[last / 4u][last % 4u];
    for (var j = 0u; j < RUN; j++) {
        out[i + j] = combine(a[o.x + j * sa], b[o.y + j * sb]);
    }
}

// The vec4 entry, for two operands of the output's own shape (no broadcast) and whole vec4s:
// 4 vec4s per invocation, no coordinate decode (on lavapipe a storage access is a per-lane loop
// whatever its width). p.n counts vec4s here. Only the vec4 entries use a4 / b4 / out4 (main_s4
// reads b as scalars), so the shared binding slots never meet in one pipeline.
@group(0) @binding(0) var<storage, read> a4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> b4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

fn combine4(x: vec4<f32>, y: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(combine(x.x, y.x), combine(x.y, y.y), combine(x.z, y.z), combine(x.w, y.w));
}

@compute @workgroup_size(16) fn main_v4(gid: Grid) {
    let i4 = (flat(gid, 16u)) * 4u;
    for (var k = 0u; k < 4u; k++) {
        if (i4 + k < p.n) {
            out4[i4 + k] = combine4(a4[i4 + k], b4[i4 + k]);
        }
    }
}

// The broadcast entries, for a last axis (of the shape with mergeable axes merged) of whole
// vec4s: each invocation computes RUN vec4s of it (RUN divides its vec4 count), the coordinate
// decoded once. p.n counts invocations; the offsets are in elements (multiples of 4 on an
// operand contiguous along the last axis).
// main_b4: both operands contiguous along the last axis (a row broadcast such as [W] onto
// [N, C, H, W], or [N, 1, H, W] onto [N, C, H, W]).
@compute @workgroup_size(64) fn main_b4(gid: Grid) {
    let inv = flat(gid, 64u);
    if (inv >= p.n) { return; }
    let i = inv * RUN * 4u;
    let o = offsets(i) / 4u;
    for (var j = 0u; j < RUN; j++) {
        out4[i / 4u + j] = combine4(a4[o.x + j], b4[o.y + j]);
    }
}

// main_s4: binding 0 contiguous along the last axis, binding 1 constant along it (a scalar, a
// per-channel [N, C, 1, 1] tensor, a column [.., H, 1]): one scalar load per run. SWAP 1: the
// operands were bound the other way round (the scalar side is the op's first operand).
override SWAP: u32 = 0u;

@compute @workgroup_size(64) fn main_s4(gid: Grid) {
    let inv = flat(gid, 64u);
    if (inv >= p.n) { return; }
    let i = inv * RUN * 4u;
    let o = offsets(i);
    let y = vec4<f32>(b[o.y]);
    for (var j = 0u; j < RUN; j++) {
        let x = a4[o.x / 4u + j];
        out4[i / 4u + j] = select(combine4(x, y), combine4(y, x), SWAP == 1u);
    }
}
