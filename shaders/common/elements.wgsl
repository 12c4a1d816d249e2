// The entry of the kernels with one invocation per element, 256 a workgroup: invocation
// i < p.n calls the includer's `fn element(i: u32)`.
#include "common/grid.wgsl"

@compute @workgroup_size(256) fn main(gid: Grid) {
    let i = flat(gid, 256u);
    if (i >= p.n) { return; }
    element(i);
}
