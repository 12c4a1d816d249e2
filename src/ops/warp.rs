//! Sampling ops: the IPM warp (a feature map sampled through a per-camera homography) and ONNX
//! GridSample (sampled at the positions of a grid tensor). Both share `shaders/warp.wgsl`.
//!
//! Conventions (identical to `torch.nn.functional.grid_sample`, so ONNX `GridSample` fuses in):
//! - Normalized coordinates run over [-1, 1] across the width (x) and height (y).
//! - `align_corners = false` (the default): -1 and 1 are the outer *edges* of the border pixels,
//!   pixel centres sit at `(2 i + 1) / size - 1`; source index = `((x + 1) size - 1) / 2`.
//! - `align_corners = true`: -1 and 1 are the *centres* of the border pixels, pixel `i` sits at
//!   `2 i / (size - 1) - 1`; source index = `(x + 1) / 2 (size - 1)`.
//! - The IPM warp's output cell (row, col) has the normalized position of its centre under the
//!   same flag, i.e. exactly the grid `affine_grid`/`linspace` builds for an Hb x Wb output:
//!   `x = (2 col + 1) / Wb - 1`, `y = (2 row + 1) / Hb - 1` (align_corners = false). Its
//!   homography H maps normalized output (BEV) to normalized input (camera) coordinates (the
//!   `H_norm` of ../shared/notes/cam2bev_conventions.md): `p = H [x, y, 1]`; `p.z <= 0` (behind
//!   the camera) reads 0; else the input is sampled at `(p.x / p.z, p.y / p.z)`.
//!   A GridSample whose grid is `H [x, y, 1]` projected for these positions is this op.
//! - Padding: zeros (outside reads 0), border (clamp), reflection (mirror about the border),
//!   applied to the continuous coordinate as torch does; nearest rounds half to even
//!   (torch's `nearbyint`); bicubic uses A = -0.75 with padding applied per tap.
//!
//! Homographies are data (a GPU tensor), so a new rig needs no recompiling; one dispatch warps
//! all B cameras.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::{Context, Pipeline};
use crate::ops::{dispatch_grid, expect_inputs, fits_u32, non_empty, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{dims4, shape_str, GpuTensor, Tensor};

const WG: u32 = 64;

/// Interpolation mode (ONNX `mode`: bilinear/linear, nearest, bicubic/cubic).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interp {
    Bilinear,
    Nearest,
    Bicubic,
}

/// What a position outside the input reads (ONNX / torch `padding_mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Padding {
    Zeros,
    Border,
    Reflection,
}

impl Interp {
    fn code(self) -> u32 {
        match self {
            Interp::Bilinear => 0,
            Interp::Nearest => 1,
            Interp::Bicubic => 2,
        }
    }
}

impl Padding {
    fn code(self) -> u32 {
        match self {
            Padding::Zeros => 0,
            Padding::Border => 1,
            Padding::Reflection => 2,
        }
    }
}

/// The IPM warp. Inputs: `x` [B, C, Hi, Wi] and `homography` [B, 3, 3] (or [1, 3, 3] / [3, 3]:
/// one matrix for every batch), row-major, normalized output -> normalized input. Output
/// [B, C, out_h, out_w].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IpmWarp {
    pub out_h: usize,
    pub out_w: usize,
    pub mode: Interp,
    pub padding: Padding,
    pub align_corners: bool,
}

impl IpmWarp {
    /// Bilinear, zero padding, align_corners = false: the network's IPM head.
    pub fn new(out_h: usize, out_w: usize) -> IpmWarp {
        IpmWarp {
            out_h,
            out_w,
            mode: Interp::Bilinear,
            padding: Padding::Zeros,
            align_corners: false,
        }
    }

    /// Number of homographies in `shape` ([Bh, 3, 3] or [3, 3]), or an error.
    fn homographies(&self, shape: &[usize], batch: usize) -> Result<usize> {
        let bh = match shape {
            [3, 3] => 1,
            [b, 3, 3] => *b,
            _ => {
                return Err(Error::shape(
                    "IpmWarp",
                    "homography",
                    format!("[{batch}, 3, 3] or [1, 3, 3]"),
                    shape_str(shape),
                ))
            }
        };
        if bh != batch && bh != 1 {
            return Err(Error::shape(
                "IpmWarp",
                "homography",
                format!("[{batch}, 3, 3] or [1, 3, 3]"),
                shape_str(shape),
            ));
        }
        Ok(bh)
    }
}

/// ONNX GridSample (opset 16/20 for 4-D inputs). Inputs: `x` [N, C, H, W], `grid`
/// [N, Hout, Wout, 2] with (x, y) normalized positions. Output [N, C, Hout, Wout].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSample {
    pub mode: Interp,
    pub padding: Padding,
    pub align_corners: bool,
}

crate::wgsl_struct! {
    pub(crate) struct WarpParams {
        n: u32,
        c: u32,
        hi: u32,
        wi: u32,
        ho: u32,
        wo: u32,
        h_stride: u32,
        total: u32,
    }
}

/// GridSample on a constant grid, made by the fusion (`passes::fuse`): per output cell four
/// source pixels (flat indices into the input plane, exact small integers held as f32) and
/// their weights, computed once at load by the CPU sampler (`GridSample::sampling_table`), so a
/// run only gathers and blends (`shaders/table_warp.wgsl`: two vec4 loads per cell, no
/// unnormalize, padding or bounds logic). Inputs x
/// [N, C, H, W] and table [N, Ho, Wo, 8] = (i0, i1, i2, i3, w0, w1, w2, w3); output
/// [N, C, Ho, Wo]. A tap of weight 0 is never read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableWarp;

/// The warp.wgsl pipeline of `source` (0: homographies, 1: a sampling grid) and sampler.
fn warp_pipeline(ctx: &Context, source: u32, s: Sampler) -> Result<Arc<Pipeline>> {
    ctx.pipeline(
        &shader!("warp"),
        "main",
        &[
            ("SOURCE", source as f64),
            ("MODE", s.mode.code() as f64),
            ("PAD", s.padding.code() as f64),
            ("ALIGN", s.align_corners as u32 as f64),
        ],
    )
}

/// The one dispatch of every sampling op (x, coords -> out, one invocation per output cell),
/// after checking that `prepare` was handed the output `expected`.
fn warp_dispatch(
    ctx: &Context,
    (label, pipeline): (&str, Arc<Pipeline>),
    h_stride: u32,
    [x, coords]: [&GpuTensor; 2],
    outputs: &Tensors,
    expected: &[usize],
) -> Result<Prepared> {
    let out = outputs[0];
    if out.shape != expected {
        return Err(Error::shape(
            label,
            "output",
            shape_str(expected),
            shape_str(&out.shape),
        ));
    }
    let [n, c, hi, wi] = dims4(&x.shape, label, "x")?;
    let [_, _, ho, wo] = dims4(&out.shape, label, "output")?;
    let total = (n * ho * wo) as u32;
    let params = WarpParams {
        n: n as u32,
        c: c as u32,
        hi: hi as u32,
        wi: wi as u32,
        ho: ho as u32,
        wo: wo as u32,
        h_stride,
        total,
    };
    dispatch_grid(
        ctx,
        label,
        &pipeline,
        &[x, coords, out],
        &params,
        total.div_ceil(WG),
    )
    .map(Prepared::one)
}

/// Both warps' sampling attributes, as the CPU twin's sampler and the shader's constants.
macro_rules! sampler {
    ($t:ty) => {
        impl $t {
            fn sampler(&self) -> Sampler {
                Sampler {
                    mode: self.mode,
                    padding: self.padding,
                    align_corners: self.align_corners,
                }
            }
        }
    };
}
sampler!(IpmWarp);
sampler!(GridSample);

impl Op for IpmWarp {
    crate::op_name!("IpmWarp");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("IpmWarp", inputs.len(), 2, 2)?;
        let [b, c, _, _] = dims4(inputs[0], "IpmWarp", "x")?;
        non_empty("IpmWarp", "x", inputs[0])?;
        self.homographies(inputs[1], b)?;
        if self.out_h == 0 || self.out_w == 0 {
            return Err(Error::invalid(
                "IpmWarp",
                format!(
                    "output size must be positive, got {}x{}",
                    self.out_h, self.out_w
                ),
            ));
        }
        let out = vec![b, c, self.out_h, self.out_w];
        fits_u32("IpmWarp", "output", &out)?;
        fits_u32("IpmWarp", "x", inputs[0])?;
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let shapes = self.output_shapes(&[&inputs[0].shape, &inputs[1].shape])?;
        let bh = self.homographies(&inputs[1].shape, inputs[0].shape[0])?;
        let stride = if bh == 1 { 0 } else { 9 };
        let (x, h) = (inputs[0], inputs[1]);
        let pipeline = warp_pipeline(ctx, 0, self.sampler())?;
        warp_dispatch(
            ctx,
            ("IpmWarp", pipeline),
            stride,
            [x, h],
            outputs,
            &shapes[0],
        )
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let shapes = self.output_shapes(&[&inputs[0].shape, &inputs[1].shape])?;
        let (x, h) = (inputs[0], inputs[1]);
        let [b, c, hi, wi] = dims4(&x.shape, "IpmWarp", "x")?;
        let bh = self.homographies(&h.shape, b)?;
        let (ho, wo) = (self.out_h, self.out_w);
        let s = self.sampler();
        let mut out = Tensor::zeros(&shapes[0]);
        for n in 0..b {
            let m = &h.data[if bh == 1 { 0 } else { n * 9 }..][..9];
            let src = &x.data[n * c * hi * wi..][..c * hi * wi];
            for row in 0..ho {
                for col in 0..wo {
                    let Some((u, v)) = ipm_source(m, col, row, wo, ho, self.align_corners) else {
                        continue;
                    };
                    for ch in 0..c {
                        out.data[((n * c + ch) * ho + row) * wo + col] =
                            s.sample(&src[ch * hi * wi..][..hi * wi], hi, wi, u, v);
                    }
                }
            }
        }
        Ok(vec![out])
    }
}

impl Op for TableWarp {
    crate::op_name!("TableWarp");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("TableWarp", inputs.len(), 2, 2)?;
        let [n, c, _, _] = dims4(inputs[0], "TableWarp", "x")?;
        non_empty("TableWarp", "x", inputs[0])?;
        match inputs[1] {
            [tn, ho, wo, 8] if *tn == n && *ho * *wo > 0 => {
                let out = vec![n, c, *ho, *wo];
                fits_u32("TableWarp", "output", &out)?;
                fits_u32("TableWarp", "x", inputs[0])?;
                Ok(vec![out])
            }
            t => Err(Error::shape(
                "TableWarp",
                "table",
                format!("[{n}, Hout, Wout, 8]"),
                shape_str(t),
            )),
        }
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let shapes = self.output_shapes(&[&inputs[0].shape, &inputs[1].shape])?;
        let pipeline = ctx.pipeline(&shader!("table_warp"), "main", &[])?;
        let io = [inputs[0], inputs[1]];
        warp_dispatch(ctx, ("TableWarp", pipeline), 0, io, outputs, &shapes[0])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let shapes = self.output_shapes(&[&inputs[0].shape, &inputs[1].shape])?;
        let (x, t) = (inputs[0], &inputs[1].data);
        let [n, c, hi, wi] = dims4(&x.shape, "TableWarp", "x")?;
        let cells = shapes[0][2] * shapes[0][3];
        let mut out = Tensor::zeros(&shapes[0]);
        for b in 0..n {
            for pix in 0..cells {
                let e = &t[(b * cells + pix) * 8..][..8];
                for ch in 0..c {
                    let plane = &x.data[(b * c + ch) * hi * wi..][..hi * wi];
                    out.data[(b * c + ch) * cells + pix] = (0..4)
                        .filter(|&k| e[4 + k] != 0.0)
                        .map(|k| e[4 + k] * plane[e[k] as usize])
                        .sum();
                }
            }
        }
        Ok(vec![out])
    }
}

impl GridSample {
    /// The TableWarp table of this sampler on the constant `grid` [N, Ho, Wo, 2] for an hi x wi
    /// input: bilinear and nearest (any padding, either align_corners), computed with the same
    /// f32 arithmetic as the GPU kernel. None: bicubic (16 taps), or a plane too large for
    /// exact f32 indices.
    pub fn sampling_table(&self, grid: &[f32], hi: usize, wi: usize) -> Option<Vec<f32>> {
        if self.mode == Interp::Bicubic || hi * wi > 1 << 24 || hi == 0 || wi == 0 {
            return None;
        }
        let s = self.sampler();
        let inside = |v: f32, size: usize| v >= 0.0 && v <= (size - 1) as f32;
        let mut t = Vec::with_capacity(grid.len() * 4);
        for uv in grid.chunks_exact(2) {
            let ix = unnormalize(uv[0], wi, self.align_corners);
            let iy = unnormalize(uv[1], hi, self.align_corners);
            let mut taps = [(0f32, 0f32); 4];
            let mut tap = |k: usize, x: f32, y: f32, w: f32| {
                if inside(x, wi) && inside(y, hi) {
                    taps[k] = ((y as usize * wi + x as usize) as f32, w);
                }
            };
            if self.mode == Interp::Nearest {
                let x = s.pad(ix, wi).round_ties_even();
                let y = s.pad(iy, hi).round_ties_even();
                tap(0, x, y, 1.0);
            } else {
                let (sx, sy) = (s.pad(ix, wi), s.pad(iy, hi));
                let (x0, y0) = (sx.floor(), sy.floor());
                let (x1, y1) = (x0 + 1.0, y0 + 1.0);
                tap(0, x0, y0, (x1 - sx) * (y1 - sy));
                tap(1, x1, y0, (sx - x0) * (y1 - sy));
                tap(2, x0, y1, (x1 - sx) * (sy - y0));
                tap(3, x1, y1, (sx - x0) * (sy - y0));
            }
            t.extend(taps.map(|p| p.0));
            t.extend(taps.map(|p| p.1));
        }
        Some(t)
    }
}

impl Op for GridSample {
    crate::op_name!("GridSample");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("GridSample", inputs.len(), 2, 2)?;
        let [n, c, _, _] = dims4(inputs[0], "GridSample", "x")?;
        non_empty("GridSample", "x", inputs[0])?;
        let g = inputs[1];
        if g.len() != 4 || g[0] != n || g[3] != 2 {
            return Err(Error::shape(
                "GridSample",
                "grid",
                format!("[{n}, Hout, Wout, 2]"),
                shape_str(g),
            ));
        }
        non_empty("GridSample", "grid", g)?;
        let out = vec![n, c, g[1], g[2]];
        fits_u32("GridSample", "output", &out)?;
        fits_u32("GridSample", "x", inputs[0])?;
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let shapes = self.output_shapes(&[&inputs[0].shape, &inputs[1].shape])?;
        let (x, g) = (inputs[0], inputs[1]);
        let pipeline = warp_pipeline(ctx, 1, self.sampler())?;
        warp_dispatch(
            ctx,
            ("GridSample", pipeline),
            0,
            [x, g],
            outputs,
            &shapes[0],
        )
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let shapes = self.output_shapes(&[&inputs[0].shape, &inputs[1].shape])?;
        let (x, g) = (inputs[0], inputs[1]);
        let [n, c, hi, wi] = dims4(&x.shape, "GridSample", "x")?;
        let (ho, wo) = (g.shape[1], g.shape[2]);
        let s = self.sampler();
        let mut out = Tensor::zeros(&shapes[0]);
        for b in 0..n {
            let src = &x.data[b * c * hi * wi..][..c * hi * wi];
            for pix in 0..ho * wo {
                let gi = (b * ho * wo + pix) * 2;
                let (u, v) = (g.data[gi], g.data[gi + 1]);
                for ch in 0..c {
                    out.data[(b * c + ch) * ho * wo + pix] =
                        s.sample(&src[ch * hi * wi..][..hi * wi], hi, wi, u, v);
                }
            }
        }
        Ok(vec![out])
    }
}

/// Normalized position of output index `i` of `size` (the centre of cell `i`).
pub fn out_coord(i: usize, size: usize, align_corners: bool) -> f32 {
    if align_corners {
        if size <= 1 {
            return 0.0;
        }
        2.0 * i as f32 / (size - 1) as f32 - 1.0
    } else {
        (2.0 * i as f32 + 1.0) / size as f32 - 1.0
    }
}

/// The normalized input position that output cell (col, row) of a `wo` x `ho` IPM warp samples,
/// or `None` when it lies behind the camera (`p.z <= 0`). `h` is the row-major 3x3 matrix.
pub fn ipm_source(
    h: &[f32],
    col: usize,
    row: usize,
    wo: usize,
    ho: usize,
    align_corners: bool,
) -> Option<(f32, f32)> {
    let gx = out_coord(col, wo, align_corners);
    let gy = out_coord(row, ho, align_corners);
    let pz = h[6] * gx + h[7] * gy + h[8];
    // Not in front of the camera, or NaN.
    if pz.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    Some((
        (h[0] * gx + h[1] * gy + h[2]) / pz,
        (h[3] * gx + h[4] * gy + h[5]) / pz,
    ))
}

/// Source index (in pixels) of a normalized coordinate.
pub fn unnormalize(v: f32, size: usize, align_corners: bool) -> f32 {
    if align_corners {
        ((v + 1.0) / 2.0) * (size - 1) as f32
    } else {
        ((v + 1.0) * size as f32 - 1.0) / 2.0
    }
}

/// torch grid_sample's sampling of one channel plane (the CPU twin of the shader).
#[derive(Clone, Copy, Debug)]
pub struct Sampler {
    pub mode: Interp,
    pub padding: Padding,
    pub align_corners: bool,
}

fn reflect(v: f32, twice_low: f32, twice_high: f32) -> f32 {
    if twice_low == twice_high {
        return 0.0;
    }
    let lo = twice_low / 2.0;
    let span = (twice_high - twice_low) / 2.0;
    let a = (v - lo).abs();
    let extra = a - span * (a / span).floor();
    let flips = (a / span).floor();
    if flips - 2.0 * (flips / 2.0).floor() == 0.0 {
        extra + lo
    } else {
        span - extra + lo
    }
}

impl Sampler {
    fn pad(&self, v: f32, size: usize) -> f32 {
        let top = (size - 1) as f32;
        match self.padding {
            Padding::Zeros => v,
            Padding::Border => v.max(0.0).min(top),
            Padding::Reflection => {
                let r = if self.align_corners {
                    reflect(v, 0.0, 2.0 * top)
                } else {
                    reflect(v, -1.0, 2.0 * size as f32 - 1.0)
                };
                r.max(0.0).min(top)
            }
        }
    }

    fn at(plane: &[f32], wi: usize, hi: usize, x: f32, y: f32) -> f32 {
        let inside = |v: f32, size: usize| v >= 0.0 && v <= (size - 1) as f32;
        if inside(x, wi) && inside(y, hi) {
            plane[y as usize * wi + x as usize]
        } else {
            0.0
        }
    }

    /// The value of `plane` (hi x wi) at normalized position (u, v).
    pub fn sample(&self, plane: &[f32], hi: usize, wi: usize, u: f32, v: f32) -> f32 {
        let ix = unnormalize(u, wi, self.align_corners);
        let iy = unnormalize(v, hi, self.align_corners);
        match self.mode {
            Interp::Nearest => {
                let x = self.pad(ix, wi).round_ties_even();
                let y = self.pad(iy, hi).round_ties_even();
                Self::at(plane, wi, hi, x, y)
            }
            Interp::Bilinear => {
                let (sx, sy) = (self.pad(ix, wi), self.pad(iy, hi));
                let (x0, y0) = (sx.floor(), sy.floor());
                let (x1, y1) = (x0 + 1.0, y0 + 1.0);
                let mut acc = 0.0;
                acc += (x1 - sx) * (y1 - sy) * Self::at(plane, wi, hi, x0, y0);
                acc += (sx - x0) * (y1 - sy) * Self::at(plane, wi, hi, x1, y0);
                acc += (x1 - sx) * (sy - y0) * Self::at(plane, wi, hi, x0, y1);
                acc += (sx - x0) * (sy - y0) * Self::at(plane, wi, hi, x1, y1);
                acc
            }
            Interp::Bicubic => {
                let (x0, y0) = (ix.floor(), iy.floor());
                let (cx, cy) = (cubic_coeffs(ix - x0), cubic_coeffs(iy - y0));
                let mut acc = 0.0;
                for (r, wy) in cy.iter().enumerate() {
                    let ty = self.pad(y0 - 1.0 + r as f32, hi);
                    let mut row = 0.0;
                    for (k, wx) in cx.iter().enumerate() {
                        let tx = self.pad(x0 - 1.0 + k as f32, wi);
                        row += Self::at(plane, wi, hi, tx, ty) * wx;
                    }
                    acc += row * wy;
                }
                acc
            }
        }
    }
}

/// Keys' cubic convolution weights (A = -0.75, as torch and ONNX use) for fraction `t`.
fn cubic_coeffs(t: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let c1 = |x: f32| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let c2 = |x: f32| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [c2(t + 1.0), c1(t), c1(1.0 - t), c2(2.0 - t)]
}

// ---- The graph nodes: ONNX `GridSample`, and IpmWarp (made by the homography-grid fusion) ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::DType;

impl GridSample {
    pub fn from_onnx(n: &OnnxNode) -> Built<GridSample> {
        let mode = match n.attrs.string("mode").as_deref() {
            None | Some("bilinear") | Some("linear") => Interp::Bilinear,
            Some("nearest") => Interp::Nearest,
            Some("bicubic") | Some("cubic") => Interp::Bicubic,
            Some(o) => {
                return Err(format!(
                    "mode `{o}` (supported: bilinear/linear, nearest, bicubic/cubic)"
                ))
            }
        };
        let padding = match n.attrs.string("padding_mode").as_deref() {
            None | Some("zeros") => Padding::Zeros,
            Some("border") => Padding::Border,
            Some("reflection") => Padding::Reflection,
            Some(o) => return Err(format!("padding_mode `{o}`")),
        };
        Ok(GridSample {
            mode,
            padding,
            align_corners: n.flag("align_corners"),
        })
    }
}

/// [N, C, Ho, Wo] for x [N, C, H, W] sampled at `what` [N, Ho, Wo, per_cell] (input 1).
fn sampled(cx: &NodeCx, what: &str, per_cell: usize) -> Result<Outputs> {
    let (x, gs) = (cx.shape(0)?, cx.shape(1)?);
    if x.len() != 4 || gs.len() != 4 || gs[0] != x[0] || gs[3] != per_cell {
        return Err(cx.err(format!(
            "input {x:?} and {what} {gs:?}: expected (N, C, H, W) and (N, Ho, Wo, {per_cell})"
        )));
    }
    Ok(vec![(vec![x[0], x[1], gs[1], gs[2]], DType::F32)])
}

impl GraphOp for GridSample {
    crate::node_kind!("GridSample");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        sampled(cx, "grid", 2)
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0, 1])])
    }
}

impl GraphOp for TableWarp {
    crate::node_kind!("TableWarp");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        sampled(cx, "table", 8)
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0, 1])])
    }
}

impl GraphOp for IpmWarp {
    crate::node_kind!("IpmWarp");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        if x.len() != 4 {
            return Err(cx.err(format!("input {x:?}: expected (N, C, H, W)")));
        }
        Ok(vec![(vec![x[0], x[1], self.out_h, self.out_w], DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        cx.input(1)?;
        Ok(vec![Kernel::new(*self, [0, 1])])
    }
}
