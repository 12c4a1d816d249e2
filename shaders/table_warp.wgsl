// TableWarp (src/ops/warp.rs): GridSample on a constant grid, the four taps of every output
// cell precomputed at load on the CPU. Per cell two vec4s: the taps' flat input-plane indices
// (exact small integers held as f32) and their weights; a tap of weight 0 is not read (it may
// lie outside the plane). Two table loads per cell instead of the grid's two plus unnormalize,
// padding and bounds logic; one invocation per output cell (b, row, col), looping channels.

#include "WarpParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> table: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: WarpParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.total) { return; }
    let plane_out = p.ho * p.wo;
    let plane_in = p.hi * p.wi;
    let b = i / plane_out;
    let o = vec4<u32>(table[2u * i]);
    let w = table[2u * i + 1u];
    var src = b * p.c * plane_in;
    var dst = b * p.c * plane_out + (i - b * plane_out);
    for (var c = 0u; c < p.c; c++) {
        var acc = 0.0;
        if (w.x != 0.0) { acc += w.x * x[src + o.x]; }
        if (w.y != 0.0) { acc += w.y * x[src + o.y]; }
        if (w.z != 0.0) { acc += w.z * x[src + o.z]; }
        if (w.w != 0.0) { acc += w.w * x[src + o.w]; }
        y[dst] = acc;
        src += plane_in;
        dst += plane_out;
    }
}
