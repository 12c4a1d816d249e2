// The builtins of every kernel's entry point, and its position in the launch grid: gpu::grid
// launches workgroups along x, then rows of them along y when there are more than 65,535.
struct Grid {
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
}

// The workgroup's index in the grid.
fn group(g: Grid) -> u32 {
    return g.wid.x + g.wid.y * g.nwg.x;
}

// The invocation's index in the grid of `wg`-wide workgroups.
fn flat(g: Grid, wg: u32) -> u32 {
    return group(g) * wg + g.lid;
}
