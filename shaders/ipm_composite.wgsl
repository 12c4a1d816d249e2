// IPM baseline composite: per BEV cell, paste the warped cameras in order (a covered cell
// overwrites), each masked to its half-space; uncovered cells take FILL.
//
// warped: [B, 2, H, W] from the nearest IPM warp: channel 0 the BEV class (as float),
//         channel 1 the coverage (1 inside the image and on a known colour, 0 elsewhere,
//         including behind the camera, where the warp reads 0).
// mask:   [B, H, W] half-space masks (1 = in the camera's half-space), fixed per rig and size.
// out:    [H, W] class indices (u32).

#include "CompositeParams"

#include "common/grid.wgsl"
@group(0) @binding(0) var<storage, read> warped: array<f32>;
@group(0) @binding(1) var<storage, read> mask: array<u32>;
@group(0) @binding(2) var<storage, read_write> out: array<u32>;
@group(0) @binding(3) var<uniform> p: CompositeParams;

@compute @workgroup_size(64) fn main(gid: Grid) {
    let i = flat(gid, 64u);
    if (i >= p.cells) { return; }
    var cls = p.fill;
    for (var k = 0u; k < p.cams; k++) {
        let covered = warped[(2u * k + 1u) * p.cells + i] > 0.5;
        if (covered && mask[k * p.cells + i] != 0u) {
            cls = u32(warped[2u * k * p.cells + i] + 0.5);
        }
    }
    out[i] = cls;
}
