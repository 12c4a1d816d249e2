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

// A lane's work in a conv-style grid: `total` workgroups of (image n, channel block, chunk of
// `wg` pixel units), chunks fastest; unit u of a `wb` x `hb` grid of them is output row
// (u / wb) * py, column (u % wb) * px. `live`: the workgroup and the unit are inside.
struct ConvTile {
    live: bool,
    n: u32,
    block: u32,
    oy: u32,
    ox: u32,
}

fn conv_tile(gid: Grid, total: u32, chunks: u32, blocks: u32, wg: u32, wb: u32, hb: u32,
             px: u32, py: u32) -> ConvTile {
    return conv_tile_packed(gid, total, chunks, blocks, blocks, 1u, wg, wb, hb, px, py);
}

// `conv_tile` with `bpw` channel blocks per workgroup (a power of two dividing `wg`): lanes are
// (block bpw, unit wg / bpw), so maps of fewer units than lanes still fill the workgroup;
// `groups` = ceil(blocks / bpw) workgroups per chunk and image.
fn conv_tile_packed(gid: Grid, total: u32, chunks: u32, groups: u32, blocks: u32, bpw: u32,
                    wg: u32, wb: u32, hb: u32, px: u32, py: u32) -> ConvTile {
    let g = group(gid);
    let t = g / chunks;
    let per = wg / bpw;
    let u = (g % chunks) * per + gid.lid % per;
    let block = (t % groups) * bpw + gid.lid / per;
    let live = g < total && u < wb * hb && block < blocks;
    return ConvTile(live, t / groups, block, (u / wb) * py, (u % wb) * px);
}
