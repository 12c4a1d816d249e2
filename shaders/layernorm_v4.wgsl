// layernorm.wgsl's row kernel for contiguous rows (inner = 1) of whole vec4s (len % 4 == 0):
// the same two passes (shifted sums, then the write) with vec4 loads and stores of x, scale
// and bias. On lavapipe a storage load is a per-lane loop whatever its width, so this issues a
// quarter of the loads (the attention blocks' token LayerNorms: rows of 16 - 128 channels).

override HAS_BIAS: u32 = 1u;
override WG: u32 = 16u;

#include "NormParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> scale: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> p: NormParams;

// A row's mean and 1 / sqrt(variance + eps), from sums shifted by its first value (so that
// E[x^2] - E[x]^2 does not cancel on rows far from zero).
fn row_stats(base: u32, len4: u32) -> vec2<f32> {
    let shift = x[base].x;
    var s = vec4<f32>(0.0);
    var q = vec4<f32>(0.0);
    for (var k = 0u; k < len4; k++) {
        let d = x[base + k] - vec4<f32>(shift);
        s += d;
        q += d * d;
    }
    let n = f32(p.len);
    let ms = (s.x + s.y + s.z + s.w) / n;
    return vec2<f32>(shift + ms, 1.0 / sqrt(max((q.x + q.y + q.z + q.w) / n - ms * ms, 0.0) + p.eps));
}

@compute @workgroup_size(WG) fn main(gid: Grid) {
    let r = flat(gid, WG);
    if (r >= p.rows) { return; }
    let len4 = p.len / 4u;
    let base = r * len4;
    let st = row_stats(base, len4);
    let mean = st.x;
    let inv = st.y;
    for (var k = 0u; k < len4; k++) {
        var v = (x[base + k] - vec4<f32>(mean)) * inv * scale[k];
        if (HAS_BIAS == 1u) { v += bias[k]; }
        y[base + k] = v;
    }
}

// `main` for adapters whose subgroups are 8 consecutive lanes (lavapipe): the 8 lanes (8
// consecutive rows) need the same scale and bias vec4s, so per 8 of them each lane loads one
// of each and hands it on by subgroupShuffle; 2 of `main`'s 5 storage accesses a vec4 become an
// eighth. Every lane runs to the end (the shuffles need the whole subgroup): rows past the last
// read the last row and store nothing.
@compute @workgroup_size(WG) fn main_sg(gid: Grid) {
    let t = flat(gid, WG);
    let live = t < p.rows;
    let r = min(t, p.rows - 1u);
    let lane = gid.lid % 8u;
    let len4 = p.len / 4u;
    let base = r * len4;
    let st = row_stats(base, len4);
    let mean = st.x;
    let inv = st.y;
    for (var k0 = 0u; k0 < len4; k0 += 8u) {
        let kl = min(k0 + lane, len4 - 1u);
        let sc = scale[kl];
        var bi = vec4<f32>(0.0);
        if (HAS_BIAS == 1u) { bi = bias[kl]; }
        for (var j = 0u; j < 8u; j++) {
            let scj = subgroupShuffle(sc, j);
            let bij = subgroupShuffle(bi, j);
            let k = k0 + j;
            if (live && k < len4) {
                y[base + k] = (x[base + k] - vec4<f32>(mean)) * inv * scj + bij;
            }
        }
    }
}
