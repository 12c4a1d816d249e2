// Repacks conv weights [Cout, Cin, KH, KW] into the register-tiled kernel's layout
// wp[cb][ci][ky][kx][4] (4 output channels per vec4, zero beyond Cout), once at prepare time.
// TRANSPOSE: ConvTranspose weights [Cin, Cout, KH, KW] (groups 1), the same output layout.

override TRANSPOSE: bool = false;

#include "PackParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> w: array<f32>;
@group(0) @binding(1) var<storage, read_write> wp: array<f32>;
@group(0) @binding(2) var<uniform> p: PackParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.total) { return; }
    // i = (((cb * cin + ci) * khw + k) * 4 + lane)
    let lane = i % 4u;
    var t = i / 4u;
    let k = t % p.khw;
    t = t / p.khw;
    let ci = t % p.cin;
    let co = (t / p.cin) * 4u + lane;
    let c = min(co, p.cout - 1u);
    let src = select((c * p.cin + ci) * p.khw + k, (ci * p.cout + c) * p.khw + k, TRANSPOSE);
    wp[i] = select(0.0, w[src], co < p.cout);
}
