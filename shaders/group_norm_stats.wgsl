// GroupNormalization / InstanceNormalization, pass 1: the mean and 1 / sqrt(var + eps) of each
// row (n, group) of `len` contiguous elements, one 64-lane workgroup per row: every lane sums
// a strided part (shifted by the row's first element, so E[(x-k)^2] - E[x-k]^2 does not cancel
// when the mean is large against the spread), then a tree reduction in workgroup memory.

#include "GroupNormParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> stats: array<f32>;
@group(0) @binding(2) var<uniform> p: GroupNormParams;

var<workgroup> s_sum: array<f32, 64>;
var<workgroup> s_sq: array<f32, 64>;

// The workgroup's (shift, sum of x - shift, sum of its square), t, reduced in workgroup memory;
// lane 0 writes row r's statistics.
fn finish(r: u32, li: u32, t: vec3<f32>) {
    s_sum[li] = t.y;
    s_sq[li] = t.z;
    workgroupBarrier();
    for (var w = 32u; w > 0u; w = w >> 1u) {
        if (li < w) {
            s_sum[li] += s_sum[li + w];
            s_sq[li] += s_sq[li + w];
        }
        workgroupBarrier();
    }
    if (li == 0u && r < p.rows) {
        let n = f32(p.len);
        let ms = s_sum[0] / n;
        stats[2u * r] = t.x + ms;
        stats[2u * r + 1u] = 1.0 / sqrt(max(s_sq[0] / n - ms * ms, 0.0) + p.eps);
    }
}

// Lane li's part of the row at `base`: (shift, sum, sum of squares).
fn sums(base: u32, li: u32) -> vec3<f32> {
    let shift = x[base];
    var s = 0.0;
    var q = 0.0;
    for (var k = li; k < p.len; k += 64u) {
        let d = x[base + k] - shift;
        s += d;
        q += d * d;
    }
    return vec3<f32>(shift, s, q);
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let r = group(gid);
    var t = vec3<f32>(0.0);
    if (r < p.rows) { t = sums(r * p.len, gid.lid); }
    finish(r, gid.lid, t);
}

// The vec4 entry (len % 4 == 0): each lane sums whole vec4s. Only this entry uses x4.
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;

fn sums4(base: u32, li: u32) -> vec3<f32> {
    let shift = x4[base].x;
    var s = 0.0;
    var q = 0.0;
    for (var k = li; k < p.len / 4u; k += 64u) {
        let d = x4[base + k] - vec4<f32>(shift);
        s += d.x + d.y + d.z + d.w;
        q += dot(d, d);
    }
    return vec3<f32>(shift, s, q);
}

@compute @workgroup_size(64) fn main_v4(gid: Grid) {
    let r = group(gid);
    var t = vec3<f32>(0.0);
    if (r < p.rows) { t = sums4(r * p.len / 4u, gid.lid); }
    finish(r, gid.lid, t);
}
