// Elementwise unary ops: y = f(x). OP selects the function at pipeline creation
// (override constant), so each variant compiles to straight-line code; the functions and their
// codes are common/unary_fns.wgsl's.

override OP: u32 = 0u;

#include "UnaryParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: UnaryParams;

#include "common/unary_fns.wgsl"

fn apply(v: f32) -> f32 {
    return unary_fn(OP, v, p.alpha, p.beta);
}

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    y[i] = apply(x[i]);
}

// The vec4 entry, for tensors of whole vec4s (the op checks numel % 4 == 0): the same function
// per component, with vec4 loads and stores and 4 vec4s per invocation (on lavapipe a storage
// access is a per-lane loop whatever its width). p.n counts vec4s here. Only this entry uses
// x4 / y4, only `main` uses x / y, so the shared binding slots never meet in one pipeline.
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y4: array<vec4<f32>>;

@compute @workgroup_size(16) fn main_v4(gid: Grid) {
    let i4 = (flat(gid, 16u)) * 4u;
    for (var k = 0u; k < 4u; k++) {
        if (i4 + k < p.n) {
            let v = x4[i4 + k];
            y4[i4 + k] = vec4<f32>(apply(v.x), apply(v.y), apply(v.z), apply(v.w));
        }
    }
}
