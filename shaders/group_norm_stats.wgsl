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

// The workgroup's sums of (x - shift) and its square, reduced in workgroup memory; lane 0
// writes row r's statistics.
fn finish(r: u32, li: u32, shift: f32, s: f32, q: f32) {
    s_sum[li] = s;
    s_sq[li] = q;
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
        stats[2u * r] = shift + ms;
        stats[2u * r + 1u] = 1.0 / sqrt(max(s_sq[0] / n - ms * ms, 0.0) + p.eps);
    }
}

@compute @workgroup_size(64) fn main(gid: Grid) {
    let r = group(gid);
    let li = gid.lid;
    var s = 0.0;
    var q = 0.0;
    var shift = 0.0;
    if (r < p.rows) {
        let base = r * p.len;
        shift = x[base];
        for (var k = li; k < p.len; k += 64u) {
            let d = x[base + k] - shift;
            s += d;
            q += d * d;
        }
    }
    finish(r, li, shift, s, q);
}

// The vec4 entry (len % 4 == 0): each lane sums whole vec4s. Only this entry uses x4.
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;

@compute @workgroup_size(64) fn main_v4(gid: Grid) {
    let r = group(gid);
    let li = gid.lid;
    var s = 0.0;
    var q = 0.0;
    var shift = 0.0;
    if (r < p.rows) {
        let base = r * p.len / 4u;
        shift = x4[base].x;
        for (var k = li; k < p.len / 4u; k += 64u) {
            let d = x4[base + k] - vec4<f32>(shift);
            s += d.x + d.y + d.z + d.w;
            q += dot(d, d);
        }
    }
    finish(r, li, shift, s, q);
}
