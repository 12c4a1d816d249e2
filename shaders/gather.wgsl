// Gather along one axis with constant indices: the data is viewed as (outer, axis, inner), the
// output as (outer, k, inner); out[o, j, i] = src[o, idx[j], i]. Indices are pre-normalized.

#include "GatherParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> src: array<f32>;
@group(0) @binding(1) var<storage, read> idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(3) var<uniform> p: GatherParams;

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    let inner = i % p.inner;
    let t = i / p.inner;
    let j = t % p.k;
    let o = t / p.k;
    dst[i] = src[(o * p.axis_dim + idx[j]) * p.inner + inner];
}

// The vec4 entry (inner % 4 == 0): p.n and p.inner count vec4s, RUN vec4s of one gathered
// slice per invocation (RUN divides inner / 4). Only this entry uses src4 / dst4.
override RUN: u32 = 1u;
@group(0) @binding(0) var<storage, read> src4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> dst4: array<vec4<f32>>;

@compute @workgroup_size(64) fn main_v4(gid: Grid) {
    let i = flat(gid, 64u) * RUN;
    if (i >= p.n) { return; }
    let inner = i % p.inner;
    let t = i / p.inner;
    let j = t % p.k;
    let o = t / p.k;
    let s = (o * p.axis_dim + idx[j]) * p.inner + inner;
    for (var r = 0u; r < RUN; r++) {
        dst4[i + r] = src4[s + r];
    }
}
