// The entry of the row kernels over a tensor viewed as [outer, len, inner] (argmax, softmax,
// layernorm): one invocation per (outer, inner) row r < p.rows, calling the includer's
// `fn row(r: u32, base: u32)`, where element k of the row is at base + k * p.inner.
// Neighbouring invocations take neighbouring rows, so loads stay coalesced for inner > 1.
#include "common/grid.wgsl"

@compute @workgroup_size(64) fn main(gid: Grid) {
    let r = flat(gid, 64u);
    if (r >= p.rows) { return; }
    let o = r / p.inner;
    row(r, o * p.len * p.inner + (r - o * p.inner));
}
