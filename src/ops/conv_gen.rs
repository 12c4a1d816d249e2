//! The generated 3x3 / 1x1 convolution kernels: one table (`VARIANTS`) that both
//! `conv.rs`'s kernel choice (work shape, pipeline) and the WGSL generator read, so a kernel's
//! unrolling and the host's dispatch geometry come from the same numbers.
//!
//! Why unrolled: on llvmpipe every storage load is a per-lane loop (~13 cycles per lane and
//! vec4), so a kernel's speed is its FMAs per load. Each input row window is loaded once per
//! input channel and feeds every tap and output row it touches; the weight vec4s come from the
//! uniform block, once per input channel. No local array is indexed dynamically, no workgroup
//! memory, no barriers.
//!
//! Plain variants (`lanes == 0`): one invocation computes `rows` x `px` pixels x 4 output
//! channels. Subgroup variants (`lanes` = G): on 8-lane subgroups (lavapipe) a storage load is
//! a per-lane loop (~6 ns per lane), a uniform gather ~3 ns per SIMD op and a broadcast from a
//! constant lane one shuffle, so the 8 lanes are G output-channel blocks x 8 / G pixel groups:
//! the G lanes of a pixel group each load 1 / G of its input window and broadcast it, and each
//! lane applies its own 4 output channels' weights to the whole window. Every lane stays alive
//! to the end (broadcasts need the whole subgroup); lanes past the edge skip their stores.

use crate::gpu::wgsl::{group_broadcast, Lines};
use crate::gpu::Shader;

/// One generated kernel: its shader name and unrolling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ConvVariant {
    pub name: &'static str,
    /// Output rows per invocation (per lane for the subgroup variants).
    pub rows: usize,
    /// Consecutive output pixels per invocation (per lane for the subgroup variants).
    pub px: usize,
    /// Output-channel blocks per pixel group of an 8-lane subgroup; 0: a plain kernel.
    pub lanes: usize,
    pub stride: usize,
    /// Kernel size: 3 (pad-left 1), 2 (pad-left 0: a ConvTranspose's stride phases) or 1 (no
    /// padding); 2 and 1 subgroup variants only.
    pub k: usize,
}

/// Lanes of the subgroups the `*sg` variants are written for.
const SG: usize = 8;

/// Every generated conv kernel; `conv.rs` maps its `ConvKernel`s onto these.
pub(crate) const K3: ConvVariant = v("conv2d_k3", 4, 16, 0, 1, 3);
pub(crate) const K3S2: ConvVariant = v("conv2d_k3s2", 4, 16, 0, 2, 3);
/// 32 pixels per lane: whole 64-pixel units (wide or 64-aligned rows).
pub(crate) const K3SG: ConvVariant = v("conv2d_k3sg", 2, 32, 4, 1, 3);
/// 16 pixels per lane: narrow or ragged rows.
pub(crate) const K3SG16: ConvVariant = v("conv2d_k3sg16", 2, 16, 4, 1, 3);
/// 8 pixels per lane: rows of 16 (the deepest levels), where a 32-pixel unit would leave half
/// its lanes' pixels past the edge.
pub(crate) const K3SG8: ConvVariant = v("conv2d_k3sg8", 2, 8, 4, 1, 3);
pub(crate) const K3SG_L2: ConvVariant = v("conv2d_k3sg_l2", 2, 16, 2, 1, 3);
pub(crate) const K3S2SG: ConvVariant = v("conv2d_k3s2sg", 2, 16, 4, 2, 3);
/// `K3S2SG` with 8 pixels per lane, for outputs 16 wide.
pub(crate) const K3S2SG8: ConvVariant = v("conv2d_k3s2sg8", 2, 8, 4, 2, 3);
pub(crate) const K1SG: ConvVariant = v("conv2d_k1sg", 2, 16, 4, 1, 1);
/// 2x2, pad-left 0: the conv over a ConvTranspose's input to its 4 stride phases.
pub(crate) const K2SG: ConvVariant = v("conv2d_k2sg", 2, 16, 4, 1, 2);
pub(crate) const VARIANTS: [ConvVariant; 10] = [
    K3, K3S2, K3SG, K3SG16, K3SG8, K3SG_L2, K3S2SG, K3S2SG8, K1SG, K2SG,
];

const fn v(
    name: &'static str,
    rows: usize,
    px: usize,
    lanes: usize,
    stride: usize,
    k: usize,
) -> ConvVariant {
    ConvVariant {
        name,
        rows,
        px,
        lanes,
        stride,
        k,
    }
}

impl ConvVariant {
    /// Output pixels one work item covers along a row (an invocation, or a whole subgroup).
    pub fn unit_px(&self) -> usize {
        // lanes == 0 (plain): one invocation; else 8 / lanes pixel groups per subgroup
        SG.checked_div(self.lanes)
            .map_or(self.px, |groups| self.px * groups)
    }

    /// Output-channel blocks one work item covers.
    pub fn blocks(&self) -> usize {
        self.lanes.max(1)
    }

    /// The composed shader (generated on first use).
    pub fn shader(self) -> Shader {
        Shader::composed(self.name, move || self.wgsl(), crate::ops::wgsl_parts)
    }

    /// vec4s of an input row window: from column S ox - 4 for 3x3 (output pixel j, tap kx
    /// reads window column S j + 3 + kx), from column S ox for 2x2 (pixel j, tap kx: column
    /// S j + kx), the P pixels themselves for 1x1.
    fn nv(&self) -> usize {
        let (s, p) = (self.stride, self.px);
        match self.k {
            3 => (s * (p - 1) + 5) / 4 + 1,
            2 => (s * (p - 1) + 1) / 4 + 1,
            _ => p / 4,
        }
    }

    /// The kernel's WGSL.
    pub fn wgsl(&self) -> String {
        let (r, p, g, s, k) = (self.rows, self.px, self.lanes, self.stride, self.k);
        let name = self.name;
        let nv = self.nv();
        let nr = s * (r - 1) + k;
        let mut o = Lines::default();
        // The header and work mapping: plain (lanes 0) or subgroup kernels.
        if let Some(ng) = SG.checked_div(g) {
            let slots = nv.div_ceil(g);
            let pads = match k {
                3 => "pad-left 1",
                2 => "pad-left 0 (the right pad reads zeros)",
                _ => "no padding",
            };
            o.w(format!(
                "// {name}: generated by src/ops/conv_gen.rs (rows {r}, px {p}, lanes {g}, stride {s}, k {k});
// edit the generator.
// {k}x{k} convolution, stride {s}, dilation 1, {pads}, groups 1, W % 4 == 0, OW % 4 == 0, for
// adapters whose subgroups are 8 lanes of one SIMD vector (lavapipe). A subgroup computes {r}
// output row(s) x {ng} x {p} pixels x {g} blocks of 4 output channels: lane = (pixel group,
// block). Per input channel and row the {g} lanes of a pixel group load its {nv}-vec4 window
// ({slots} loads each) and broadcast it; weights come from the uniform block. See
// docs/performance.md.

{pre}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {{
    // One subgroup per (n, block group, pixel unit), pixel units fastest. Lanes past `total`
    // compute a clamped unit and store nothing. p.blocks: 4-channel blocks in this dispatch,
    // p.chunks: groups of {g} of them, p.total: invocations (8 per subgroup), WG a multiple of 8.
    let t = (wid.x + wid.y * nwg.x) * WG + lid;
    let live = t < p.total;
    let sg = min(t, p.total - 1u) / 8u;
    let lane = lid % 8u;
    let grp = lane / {g}u; // pixel group
    let q = lane % {g}u; // block within the group
    let rows = (p.oh + {r1}u) / {r}u;
    let per = rows * p.owb;
    let pix = sg % per;
    let cg = (sg / per) % p.chunks;
    let n = sg / (per * p.chunks);
    let cbl_raw = cg * {g}u + q;
    let cbl = min(cbl_raw, p.blocks - 1u);
    let oy = (pix / p.owb) * {r}u;
    let ox = (pix % p.owb) * {ngp}u + grp * {p}u;
    let w4 = p.w / 4u;
    let b0 = {s}u * ox / 4u - {halo}u; // the window's first block (wraps at the left edge)",
                pre = preamble(16),
                r1 = r - 1,
                ngp = ng * p,
                halo = if k == 3 { 1 } else { 0 },
            ));
        } else {
            o.w(format!(
                "// {name}: generated by src/ops/conv_gen.rs (stride {s}, rows {r}, px {p}); edit the generator.
// 3x3 convolution, stride {s}, dilation 1, pad-left 1, groups 1, W % 4 == 0, OW % 4 == 0.
// Each invocation computes {r} output row(s) x {p} consecutive output pixels x 4 output channels
// ({rp} vec4 accumulators). Per input channel it loads the 9 weight vec4s once (uniform block:
// one gather per component on lavapipe, where a storage load is a per-lane loop) and each of the
// {nr} input rows' window of {nv} vec4s from column {s} ox - 4 once, reusing it for every tap and
// output row it feeds. Stores are vec4. See docs/performance.md.

{pre}

{entry}
    // Lanes may span channel blocks (their weight gathers are per lane anyway), so small maps
    // still fill the SIMD lanes.
    let w4 = p.w / 4u;
    let b0 = {s}u * ox / 4u - 1u; // window block of column {s} ox - 4 (wraps at the left edge)",
                rp = r * p,
                pre = preamble(64),
                entry = flat_entry(r, p),
            ));
        }
        accumulators(&mut o, r, p, "vec4<f32>(0.0)");
        o.w("        let plane = (n * p.cin + p.ci0 + ci) * p.h * w4;");
        o.w(format!(
            "        let wb = (cbl * p.ncin + ci) * {}u;",
            k * k
        ));
        for t in 0..k * k {
            o.w(format!(
                "        let w{}{} = p.wt[wb + {t}u];",
                t / k,
                t % k
            ));
        }
        for ir in 0..nr {
            o.w("        {");
            o.w(format!("            let iy = {s}u * oy + {ir}u - p.pt;"));
            if g == 0 {
                for v in 0..nv {
                    o.w(format!(
                        "            let v{v} = ldv(plane, iy, b0 + {v}u, w4);"
                    ));
                }
            } else {
                self.broadcasts(&mut o, nv);
            }
            for orow in 0..r {
                let Some(ky) = ir.checked_sub(s * orow).filter(|ky| *ky < k) else {
                    continue;
                };
                // Plain kernels run taps outermost, subgroup kernels pixels (the generators'
                // historical order; each accumulator sees its taps in the same order).
                let taps: Vec<(usize, usize)> = if g == 0 {
                    (0..k).flat_map(|kx| (0..p).map(move |j| (j, kx))).collect()
                } else {
                    (0..p).flat_map(|j| (0..k).map(move |kx| (j, kx))).collect()
                };
                let halo = if k == 3 { 3 } else { 0 };
                for (j, kx) in taps {
                    let c = s * j + halo + kx;
                    o.w(format!(
                        "            a{orow}_{j} = a{orow}_{j} + w{ky}{kx} * v{}.{};",
                        c / 4,
                        COMP[c % 4]
                    ));
                }
            }
            o.w("        }");
        }
        o.w("    }");
        if g == 0 {
            o.extend(stores(r, p, ""));
        } else {
            o.w("    let ok = live && cbl_raw < p.blocks;");
            o.extend(stores(r, p, "ok && "));
        }
        o.w("}");
        o.finish()
    }

    /// The subgroup kernels' window: each lane loads `slots` vec4s, then every lane takes
    /// window vec4 v from lane (its pixel group, v % G) by broadcast.
    fn broadcasts(&self, o: &mut Lines, nv: usize) {
        let g = self.lanes;
        let ng = SG / g;
        for k in 0..nv.div_ceil(g) {
            o.w(format!(
                "            let l{k} = ldv(plane, iy, b0 + {}u + q, w4);",
                k * g
            ));
        }
        for v in 0..nv {
            let (k, src) = (v / g, v % g);
            let terms = group_broadcast(&format!("l{k}"), src, g, ng, "grp");
            o.w(format!("            let v{v} = {terms};"));
        }
    }
}

const COMP: [&str; 4] = ["x", "y", "z", "w"];

/// The epilogue: each of the 4 output channels of block `cbl`, R rows x P pixels from the
/// accumulators a<row>_<pixel>, as vec4 stores (`guard`: an extra condition, e.g. a live lane).
fn stores(r: usize, p: usize, guard: &str) -> Lines {
    let mut o = Lines::default();
    o.w("    let co0 = (p.cb0 + cbl) * 4u;");
    for (ln, comp) in COMP.iter().enumerate() {
        o.w(format!("    if ({guard}co0 + {ln}u < p.cout) {{"));
        o.w(format!("        let bv = bias[co0 + {ln}u];"));
        for r_ in 0..r {
            o.w(format!(
                "        let base{r_} = (((n * p.cout + co0 + {ln}u) * p.oh + oy + {r_}u) * p.ow + ox) / 4u;"
            ));
            o.w(format!("        let okr{r_} = oy + {r_}u < p.oh;"));
            for q in 0..p / 4 {
                let vals: Vec<String> = (0..4)
                    .map(|e| format!("a{r_}_{}.{comp}", 4 * q + e))
                    .collect();
                o.w(format!(
                    "        put(base{r_} + {q}u, okr{r_} && ox + {}u < p.ow, vec4<f32>({}), bv);",
                    4 * q,
                    vals.join(", ")
                ));
            }
        }
        o.w("    }");
    }
    o
}

/// The accumulators a<row>_<pixel> of `r` rows x `p` pixels, set to `zero`, and the head of the
/// loop over the input channels of this dispatch.
fn accumulators(o: &mut Lines, r: usize, p: usize, zero: &str) {
    for r_ in 0..r {
        for j in 0..p {
            o.w(format!("    var a{r_}_{j} = {zero};"));
        }
    }
    o.w("    for (var ci = 0u; ci < p.ncin; ci++) {");
}

/// The entry point of the kernels with one invocation per work item (the plain k3 kernels and
/// the grouped ones): (n, channel slot `cbl` of p.blocks, block of `r` rows x `p` pixels),
/// pixel blocks fastest; p.total counts invocations.
fn flat_entry(r: usize, p: usize) -> String {
    format!(
        "@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {{
    let t = (wid.x + wid.y * nwg.x) * WG + lid;
    if (t >= p.total) {{ return; }}
    let rows = (p.oh + {r1}u) / {r}u;
    let per = rows * p.owb;
    let pix = t % per;
    let cbl = (t / per) % p.blocks;
    let n = t / (per * p.blocks);
    let oy = (pix / p.owb) * {r}u;
    let ox = (pix % p.owb) * {p}u;",
        r1 = r - 1
    )
}

/// The shared part (common/conv_k3.wgsl: uniform block, bindings, store epilogue, row
/// loader) and the workgroup size.
fn preamble(wg: usize) -> String {
    format!(
        "alias act_t = vec4<f32>;
alias in_t = vec4<f32>;
#include \"common/epilogue.wgsl\"
override WG: u32 = {wg}u;
#include \"common/conv_k3.wgsl\""
    )
}

/// One generated grouped / depthwise kernel (`conv2d_dw*`): kernel size `k`, stride and
/// dilation (both axes alike) and the block one invocation computes, `rows` x `px` output
/// pixels of one output channel. `vin`: input rows read as vec4 blocks (W % 4 == 0), else as
/// scalars; `vstore`: vec4 stores (OW % 4 == 0), else scalar stores.
///
/// Why this shape (lavapipe): a depthwise conv has only k x k multiply-adds per output, so the
/// direct grouped kernel (4 pixels per invocation, one scalar load per tap and pixel) spends
/// nearly all its time in storage loads. Here each input row segment is loaded once as vec4s
/// and feeds every tap and output row it touches, and the channel's weights come from the
/// uniform block (gathers, not per-lane loops), once per input channel of the group.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct DwVariant {
    pub name: &'static str,
    pub k: usize,
    pub stride: usize,
    pub dil: usize,
    pub rows: usize,
    pub px: usize,
    pub vin: bool,
    pub vstore: bool,
}

const fn dw(
    name: &'static str,
    k: usize,
    stride: usize,
    dil: usize,
    rows: usize,
    (vin, vstore): (bool, bool),
) -> DwVariant {
    DwVariant {
        name,
        k,
        stride,
        dil,
        rows,
        // Scalar-input rows are the narrow maps (7 and 14 wide in the zoo's nets): 8 pixels.
        px: if vin { 16 } else { 8 },
        vin,
        vstore,
    }
}

/// (vin, vstore) of the three kinds of `DwVariant`.
const V4: (bool, bool) = (true, true);
const V4S: (bool, bool) = (true, false);
const S: (bool, bool) = (false, false);

/// Every generated grouped-conv kernel: 3x3 / 5x5 / 7x7 at stride 1, 3x3 / 5x5 at stride 2
/// (MobileNet / EfficientNet downsampling), 3x3 / 5x5 at dilation 2 (the segmentation heads'
/// dilated stages); each with vec4 input and stores, vec4 input and scalar stores (`_s`, OW %
/// 4 != 0) and scalar input and stores (`_x`, W % 4 != 0). 4 output rows at stride 1 and
/// dilation 1 (the input rows a block reads, (rows + k - 1) / rows per output row, are its
/// loads), 2 at stride or dilation 2 (LLVM compile time and registers).
pub(crate) const DW_VARIANTS: [DwVariant; 21] = [
    dw("conv2d_dw_k3", 3, 1, 1, 4, V4),
    dw("conv2d_dw_k3_s", 3, 1, 1, 4, V4S),
    dw("conv2d_dw_k3_x", 3, 1, 1, 4, S),
    dw("conv2d_dw_k3s2", 3, 2, 1, 2, V4),
    dw("conv2d_dw_k3s2_s", 3, 2, 1, 2, V4S),
    dw("conv2d_dw_k3s2_x", 3, 2, 1, 2, S),
    dw("conv2d_dw_k5", 5, 1, 1, 4, V4),
    dw("conv2d_dw_k5_s", 5, 1, 1, 4, V4S),
    dw("conv2d_dw_k5_x", 5, 1, 1, 4, S),
    dw("conv2d_dw_k5s2", 5, 2, 1, 2, V4),
    dw("conv2d_dw_k5s2_s", 5, 2, 1, 2, V4S),
    dw("conv2d_dw_k5s2_x", 5, 2, 1, 2, S),
    dw("conv2d_dw_k7", 7, 1, 1, 4, V4),
    dw("conv2d_dw_k7_s", 7, 1, 1, 4, V4S),
    dw("conv2d_dw_k7_x", 7, 1, 1, 4, S),
    dw("conv2d_dw_k3d2", 3, 1, 2, 2, V4),
    dw("conv2d_dw_k3d2_s", 3, 1, 2, 2, V4S),
    dw("conv2d_dw_k3d2_x", 3, 1, 2, 2, S),
    dw("conv2d_dw_k5d2", 5, 1, 2, 2, V4),
    dw("conv2d_dw_k5d2_s", 5, 1, 2, 2, V4S),
    dw("conv2d_dw_k5d2_x", 5, 1, 2, 2, S),
];

impl DwVariant {
    /// The table's kernel for these attributes, if any (`pl` must be the "same" pad-left
    /// dil (k - 1) / 2: the window's columns are compile-time constants).
    pub fn find(
        k: usize,
        stride: usize,
        dil: usize,
        pl: usize,
        (vin, vstore): (bool, bool),
    ) -> Option<Self> {
        DW_VARIANTS.iter().copied().find(|v| {
            v.k == k
                && v.stride == stride
                && v.dil == dil
                && (v.vin, v.vstore) == (vin, vstore)
                && pl == dil * (k - 1) / 2
        })
    }

    /// vec4 weight slots per (output channel, input channel of its group): the k x k taps.
    pub fn nq(&self) -> usize {
        (self.k * self.k).div_ceil(4)
    }

    /// The composed shader (generated on first use).
    pub fn shader(self) -> Shader {
        Shader::composed(self.name, move || self.wgsl(), crate::ops::wgsl_parts)
    }

    /// Left pad, columns before the window's first column (`4 hb` with vec4 input, else the
    /// pad itself), the elements (vec4s or scalars) of a window, and the column of output pixel
    /// j's tap kx in the window.
    fn window(&self) -> (usize, usize, usize, impl Fn(usize, usize) -> usize) {
        let (k, s, d, p) = (self.k, self.stride, self.dil, self.px);
        let pl = d * (k - 1) / 2;
        let halo = if self.vin { 4 * pl.div_ceil(4) } else { pl };
        let col = move |j: usize, kx: usize| s * j + d * kx + halo - pl;
        let last = col(p - 1, k - 1);
        let n = if self.vin { last / 4 + 1 } else { last + 1 };
        (pl, halo, n, col)
    }

    /// The kernel's WGSL.
    pub fn wgsl(&self) -> String {
        let (k, s, d, r, p) = (self.k, self.stride, self.dil, self.rows, self.px);
        let name = self.name;
        let (pl, halo, nv, col) = self.window();
        let (ein, b0, w4, what) = if self.vin {
            (
                "vec4<f32>",
                format!("{s}u * ox / 4u - {}u", halo / 4),
                "p.w / 4u",
                "vec4",
            )
        } else {
            ("f32", format!("{s}u * ox - {halo}u"), "p.w", "scalar")
        };
        let nq = self.nq();
        let nr = s * (r - 1) + d * (k - 1) + 1;
        let (elem, store) = if self.vstore {
            ("vec4<f32>", "vec4")
        } else {
            ("f32", "scalar")
        };
        let mut o = Lines::default();
        o.w(format!(
            "// {name}: generated by src/ops/conv_gen.rs (k {k}, stride {s}, dilation {d}, rows {r}, px {p});
// edit the generator.
// Grouped / depthwise {k}x{k} convolution, stride {s}, dilation {d}, pad-left {pl}, {what}
// input loads, {store} stores. Each invocation computes {r} output row(s) x {p} consecutive pixels of one
// output channel. Per input channel of its group it reads the {k}x{k} weights once ({nq} vec4s
// of the uniform block: gathers on lavapipe, where a storage load is a per-lane loop) and each
// of the {nr} input rows' {nv}-element window from column {s} ox - {halo} once, reusing it for
// every tap and output row it feeds. See docs/performance.md.

alias act_t = {elem};
alias in_t = {ein};
#include \"common/epilogue.wgsl\"
override WG: u32 = 16u;
#include \"common/conv_k3.wgsl\"

{entry}
    // cbl: an output channel here (p.blocks of them in this dispatch, from p.cb0), so the
    // lanes of a SIMD vector mostly share one; p.ncin / p.cm: input / output channels per group.
    let co = p.cb0 + cbl;
    let w4 = {w4}; // row length in input elements
    let b0 = {b0}; // the window's first element (wraps at the left edge)
    let cg = (co / p.cm) * p.ncin; // the group's first input channel",
            entry = flat_entry(r, p),
        ));
        accumulators(&mut o, r, p, "0.0");
        o.w("        let plane = (n * p.cin + cg + ci) * p.h * w4;");
        o.w(format!("        let wb = (cbl * p.ncin + ci) * {nq}u;"));
        for q in 0..nq {
            o.w(format!("        let q{q} = p.wt[wb + {q}u];"));
        }
        for ir in 0..nr {
            // (output row, kernel row) pairs this input row feeds: ir = s orow + d ky
            let uses: Vec<(usize, usize)> = (0..r)
                .filter_map(|orow| {
                    let off = ir.checked_sub(s * orow)?;
                    (off % d == 0 && off / d < k).then_some((orow, off / d))
                })
                .collect();
            if uses.is_empty() {
                continue;
            }
            o.w("        {");
            o.w(format!("            let iy = {s}u * oy + {ir}u - p.pt;"));
            for v in 0..nv {
                o.w(format!(
                    "            let v{v} = ldv(plane, iy, b0 + {v}u, w4);"
                ));
            }
            for (orow, ky) in uses {
                for j in 0..p {
                    for kx in 0..k {
                        let (c, t) = (col(j, kx), ky * k + kx);
                        let v = if self.vin {
                            format!("v{}.{}", c / 4, COMP[c % 4])
                        } else {
                            format!("v{c}")
                        };
                        o.w(format!(
                            "            a{orow}_{j} = a{orow}_{j} + q{}.{} * {v};",
                            t / 4,
                            COMP[t % 4],
                        ));
                    }
                }
            }
            o.w("        }");
        }
        o.w("    }");
        o.w("    let bv = bias[co];");
        for r_ in 0..r {
            o.w(format!(
                "    let base{r_} = ((n * p.cout + co) * p.oh + oy + {r_}u) * p.ow + ox;"
            ));
            o.w(format!("    let okr{r_} = oy + {r_}u < p.oh;"));
            if self.vstore {
                for q in 0..p / 4 {
                    let vals: Vec<String> =
                        (0..4).map(|e| format!("a{r_}_{}", 4 * q + e)).collect();
                    o.w(format!(
                        "    put(base{r_} / 4u + {q}u, okr{r_} && ox + {}u < p.ow, vec4<f32>({}), bv);",
                        4 * q,
                        vals.join(", ")
                    ));
                }
            } else {
                for j in 0..p {
                    o.w(format!(
                        "    put(base{r_} + {j}u, okr{r_} && ox + {j}u < p.ow, a{r_}_{j}, bv);"
                    ));
                }
            }
        }
        o.w("}");
        o.finish()
    }
}
