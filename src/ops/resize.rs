//! Resize: nearest (4 rounding modes) and linear (n-linear) over any dims, with every ONNX
//! coordinate transformation mode. The per-dim coordinate mapping is computed once here
//! (`taps`) and shared by the shader and the CPU twin.

use std::ops::Range;

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::divide::Division;
use crate::ops::layout::strides;
use crate::ops::{dispatch_grid, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, Tensor};

const WG: u32 = 64;
use crate::ops::layout::MAX_RANK;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResizeMode {
    Nearest,
    Linear,
    Cubic,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoordMode {
    HalfPixel,
    HalfPixelSymmetric,
    PytorchHalfPixel,
    AlignCorners,
    Asymmetric,
    TfCropAndResize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NearestMode {
    RoundPreferFloor,
    RoundPreferCeil,
    Floor,
    Ceil,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Resize {
    pub mode: ResizeMode,
    pub coord: CoordMode,
    pub nearest: NearestMode,
    /// Per-dim scale (output / input) used by the coordinate transformation.
    pub scales: Vec<f32>,
    /// Per-dim roi: all starts, then all ends (tf_crop_and_resize only).
    pub roi: Vec<f32>,
    pub extrapolation_value: f32,
    /// Cubic convolution coefficient (ONNX `cubic_coeff_a`, default -0.75).
    pub cubic_coeff_a: f32,
    /// Cubic: taps outside the input get weight 0 and the rest are renormalized.
    pub exclude_outside: bool,
    pub out_shape: Vec<usize>,
}

/// One output coordinate's source: up to 4 input indices and their weights; `idx[0] < 0`
/// marks an extrapolated cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tap {
    pub idx: [f32; 4],
    pub w: [f32; 4],
}

const EXTRAPOLATE: Tap = Tap {
    idx: [-1.0; 4],
    w: [0.0; 4],
};

/// The cubic convolution weights of offsets -1, 0, 1, 2 at fraction `t` (coefficient `a`).
fn cubic_weights(t: f32, a: f32) -> [f32; 4] {
    let near = |x: f32| ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0;
    let far = |x: f32| ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

impl Resize {
    /// A resize of `x` to `out` in `mode` / `coord` / `nearest`, ONNX's defaults otherwise
    /// (scales out / in, no roi, cubic a = -0.75): what benchmarks and tests build.
    pub fn to_shape(
        mode: ResizeMode,
        (coord, nearest): (CoordMode, NearestMode),
        x: &[usize],
        out: &[usize],
    ) -> Resize {
        Resize {
            mode,
            coord,
            nearest,
            scales: x
                .iter()
                .zip(out)
                .map(|(&i, &o)| o as f32 / i as f32)
                .collect(),
            roi: vec![],
            extrapolation_value: 0.0,
            cubic_coeff_a: -0.75,
            exclude_outside: false,
            out_shape: out.to_vec(),
        }
    }
    fn source_coord(&self, k: usize, x: usize, len_in: usize, len_out: usize) -> f32 {
        let s = self.scales[k];
        let x = x as f32;
        // As the ONNX reference: the resized length in the formulas is scale * input length
        // (a float), not the rounded output size.
        let (li, lo_int) = (len_in as f32, len_out as f32);
        let lo = s * li;
        match self.coord {
            CoordMode::HalfPixel => (x + 0.5) / s - 0.5,
            CoordMode::HalfPixelSymmetric => {
                let adjustment = lo_int / lo;
                let center = li / 2.0;
                let offset = center * (1.0 - adjustment);
                offset + (x + 0.5) / s - 0.5
            }
            CoordMode::PytorchHalfPixel => {
                if lo != 1.0 {
                    (x + 0.5) / s - 0.5
                } else {
                    -0.5
                }
            }
            CoordMode::AlignCorners => {
                if lo == 1.0 {
                    0.0
                } else {
                    x * (li - 1.0) / (lo - 1.0)
                }
            }
            CoordMode::Asymmetric => x / s,
            CoordMode::TfCropAndResize => {
                let r = self.scales.len();
                let (a, b) = (self.roi[k], self.roi[r + k]);
                if lo != 1.0 {
                    a * (li - 1.0) + x * (b - a) * (li - 1.0) / (lo - 1.0)
                } else {
                    0.5 * (a + b) * (li - 1.0)
                }
            }
        }
    }

    /// Taps used per coordinate of dim k.
    fn count(&self, k: usize, input: &[usize]) -> usize {
        let identity = input[k] == self.out_shape[k]
            && self.scales[k] == 1.0
            && self.coord != CoordMode::TfCropAndResize;
        match self.mode {
            _ if identity => 1,
            ResizeMode::Nearest => 1,
            ResizeMode::Linear => 2,
            ResizeMode::Cubic => 4,
        }
    }

    /// The taps of every output coordinate of every dim, concatenated, each dim's offset and
    /// tap count.
    pub fn taps(&self, input: &[usize]) -> Result<(Vec<Tap>, Vec<usize>, Vec<usize>)> {
        let r = input.len();
        if self.scales.len() != r
            || self.out_shape.len() != r
            || (self.coord == CoordMode::TfCropAndResize && self.roi.len() != 2 * r)
        {
            return Err(Error::shape(
                "Resize",
                "input",
                format!("rank {} (scales {:?})", self.scales.len(), self.scales),
                format!("{input:?}"),
            ));
        }
        if input.contains(&0) {
            return Err(Error::shape(
                "Resize",
                "input",
                "no zero-sized dimension",
                format!("{input:?}"),
            ));
        }
        let mut taps = Vec::new();
        let mut offs = Vec::new();
        let mut counts = Vec::new();
        for k in 0..r {
            offs.push(taps.len());
            let count = self.count(k, input);
            counts.push(count);
            let (li, lo) = (input[k], self.out_shape[k]);
            let max = (li - 1) as f32;
            for x in 0..lo {
                if count == 1 && self.mode != ResizeMode::Nearest {
                    taps.push(Tap {
                        idx: [x as f32, 0.0, 0.0, 0.0],
                        w: [1.0, 0.0, 0.0, 0.0],
                    });
                    continue;
                }
                let c = self.source_coord(k, x, li, lo);
                if self.coord == CoordMode::TfCropAndResize && (c < 0.0 || c > max) {
                    taps.push(EXTRAPOLATE);
                    continue;
                }
                let tap = match self.mode {
                    ResizeMode::Nearest => {
                        let f = c.floor();
                        let frac = c - f;
                        let v = match self.nearest {
                            NearestMode::RoundPreferFloor => {
                                if frac == 0.5 {
                                    f
                                } else {
                                    c.round()
                                }
                            }
                            NearestMode::RoundPreferCeil => {
                                if frac == 0.5 {
                                    f + 1.0
                                } else {
                                    c.round()
                                }
                            }
                            NearestMode::Floor => f,
                            NearestMode::Ceil => c.ceil(),
                        };
                        Tap {
                            idx: [v.clamp(0.0, max), 0.0, 0.0, 0.0],
                            w: [1.0, 0.0, 0.0, 0.0],
                        }
                    }
                    ResizeMode::Linear => {
                        let c = c.clamp(0.0, max);
                        let i0 = c.floor();
                        let w1 = c - i0;
                        Tap {
                            idx: [i0, (i0 + 1.0).min(max), 0.0, 0.0],
                            w: [1.0 - w1, w1, 0.0, 0.0],
                        }
                    }
                    ResizeMode::Cubic => {
                        let f = c.floor();
                        let mut w = cubic_weights(c - f, self.cubic_coeff_a);
                        let mut idx = [0f32; 4];
                        for j in 0..4 {
                            let s = f - 1.0 + j as f32;
                            if self.exclude_outside && (s < 0.0 || s > max) {
                                w[j] = 0.0;
                            }
                            idx[j] = s.clamp(0.0, max);
                        }
                        if self.exclude_outside {
                            let sum: f32 = w.iter().sum();
                            if sum != 0.0 {
                                w.iter_mut().for_each(|v| *v /= sum);
                            }
                        }
                        Tap { idx, w }
                    }
                };
                taps.push(tap);
            }
        }
        Ok((taps, offs, counts))
    }
}

crate::wgsl_struct! {
    /// The upscaling kernels' uniform block (resize_nearest2x, resize_linear_up).
    pub(crate) struct Double2xParams {
        /// input vec4s: planes * in_h * in_w / 4
        n4: u32,
        in_h: u32,
        /// in_w / 4
        w4: u32,
        _p: u32,
    }
}

crate::wgsl_struct! {
    pub(crate) struct ResizeParams {
        n: u32, rank: u32, extrapolation: f32, _pad: u32,
        out_shape: [u32; MAX_RANK], in_strides: [u32; MAX_RANK],
        offsets: [u32; MAX_RANK], counts: [u32; MAX_RANK],
    }
}

crate::wgsl_struct! {
    pub(crate) struct Resize2dParams {
        n: u32,
        in_h: u32,
        in_w: u32,
        out_h: u32,
        out_w: u32,
        cy: u32,
        cx: u32,
        off_y: u32,
        off_x: u32,
        extrapolation: f32,
        _p: [u32; 2],
    }
}

/// Two weighted taps give the same sum: the weight each index gets, taps at zero weight left
/// out (a clamped edge: the tables' (0, 1) at weights (1, 0) is 0.25 x[0] + 0.75 x[0]).
fn same_sum(a: &[(i64, f32); 2], b: &[(i64, f32); 2]) -> bool {
    let per_index = |t: &[(i64, f32); 2]| {
        let mut m = std::collections::BTreeMap::new();
        for &(i, w) in t {
            *m.entry(i).or_insert(0.0f32) += w;
        }
        m.retain(|_, w| *w != 0.0);
        m
    };
    per_index(a) == per_index(b)
}

impl Op for Resize {
    crate::op_name!("Resize");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        crate::ops::expect_inputs("Resize", inputs.len(), 1, 1)?;
        if inputs[0].len() > MAX_RANK {
            return Err(Error::shape(
                "Resize",
                "input",
                format!("rank <= {MAX_RANK}"),
                format!("{:?}", inputs[0]),
            ));
        }
        self.taps(inputs[0])?;
        Ok(vec![self.out_shape.clone()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let x = &inputs[0].shape;
        let (taps, offs, counts) = self.taps(x)?;
        let idx: Vec<f32> = taps.iter().flat_map(|t| t.idx).collect();
        let wts: Vec<f32> = taps.iter().flat_map(|t| t.w).collect();
        let idx_t = ctx.upload(&Tensor {
            shape: vec![idx.len()],
            data: idx,
        })?;
        let wts_t = ctx.upload(&Tensor {
            shape: vec![wts.len()],
            data: wts,
        })?;
        let st = strides(x);
        let mut p = ResizeParams {
            n: outputs[0].numel() as u32,
            rank: x.len() as u32,
            extrapolation: self.extrapolation_value,
            _pad: 0,
            out_shape: [1; MAX_RANK],
            in_strides: [0; MAX_RANK],
            offsets: [0; MAX_RANK],
            counts: [1; MAX_RANK],
        };
        for k in 0..x.len() {
            p.out_shape[k] = self.out_shape[k] as u32;
            p.in_strides[k] = st[k] as u32;
            p.offsets[k] = offs[k] as u32;
            p.counts[k] = counts[k] as u32;
        }
        let r = x.len();
        // Only the two trailing dims resized (NCHW images): the plane kernel.
        let leading_identity = r >= 2
            && (0..r - 2).all(|k| {
                counts[k] == 1
                    && taps[offs[k]..offs[k] + self.out_shape[k]]
                        .iter()
                        .enumerate()
                        .all(|(c, t)| t.idx[0] == c as f32)
            });
        // Nearest 2x upscale of both trailing dims (U-Net upsampling): output c reads c / 2.
        let doubles = |k: usize| {
            counts[k] == 1
                && self.out_shape[k] == 2 * x[k]
                && taps[offs[k]..offs[k] + self.out_shape[k]]
                    .iter()
                    .enumerate()
                    .all(|(c, t)| t.idx[0] == (c / 2) as f32 && t.w[0] == 1.0)
        };
        // Bilinear upscale by S in {2, 4, 8, 16} with half-pixel centres: output S j + r is
        // (-f) x[j-1] + (1+f) x[j] for f = (r + 0.5) / S - 0.5 < 0, else (1-f) x[j] + f x[j+1],
        // indices clamped (the same sums as the tables', exactly: f is a dyadic fraction).
        let bilinear = |k: usize, s: usize| {
            let last = x[k] as i64 - 1;
            counts[k] == 2
                && self.out_shape[k] == s * x[k]
                && taps[offs[k]..offs[k] + self.out_shape[k]]
                    .iter()
                    .enumerate()
                    .all(|(c, t)| {
                        let j = (c / s) as i64;
                        let f = ((c % s) as f32 + 0.5) / s as f32 - 0.5;
                        let want = match f < 0.0 {
                            true => [((j - 1).max(0), -f), (j, 1.0 + f)],
                            false => [(j, 1.0 - f), ((j + 1).min(last), f)],
                        };
                        let have = [(t.idx[0] as i64, t.w[0]), (t.idx[1] as i64, t.w[1])];
                        same_sum(&have, &want)
                    })
        };
        let factor = [2, 4, 8, 16]
            .into_iter()
            .find(|&s| bilinear(r - 2, s) && bilinear(r - 1, s));
        // (shader, constants, label, entry point, invocations per input vec4)
        let kernel = match (doubles(r - 2) && doubles(r - 1), factor) {
            (true, _) => Some((
                shader!("resize_nearest2x"),
                vec![],
                "Resize nearest 2x",
                "main",
                1,
            )),
            // S >= 8: one output row of the S x S block per invocation (`main_rows`: SegFormer's
            // 8x 1.6 -> 0.7 ms, DeepLabV3's 16x 14.6 ms in the plane kernel -> 1.1).
            (_, Some(s)) => Some((
                shader!("resize_linear_up"),
                vec![("S", s as f64)],
                "Resize linear up",
                if s >= 8 { "main_rows" } else { "main" },
                if s >= 8 { s as u32 } else { 1 },
            )),
            _ => None,
        };
        if let (true, Some((shader, consts, label, entry, per)), 0) =
            (leading_identity, kernel, x[r - 1] % 4)
        {
            let n4 = (inputs[0].numel() / 4) as u32;
            let q = Double2xParams {
                n4,
                in_h: x[r - 2] as u32,
                w4: (x[r - 1] / 4) as u32,
                _p: 0,
            };
            let pipe = ctx.pipeline(&shader, entry, &consts)?;
            let io = [inputs[0], outputs[0]];
            let d = dispatch_grid(ctx, label, &pipe, &io, &q, (n4 * per).div_ceil(WG))?;
            return Ok(Prepared::one(d));
        }
        if leading_identity {
            let q = Resize2dParams {
                n: p.n,
                in_h: x[r - 2] as u32,
                in_w: x[r - 1] as u32,
                out_h: self.out_shape[r - 2] as u32,
                out_w: self.out_shape[r - 1] as u32,
                cy: counts[r - 2] as u32,
                cx: counts[r - 1] as u32,
                off_y: offs[r - 2] as u32,
                off_x: offs[r - 1] as u32,
                extrapolation: self.extrapolation_value,
                _p: [0; 2],
            };
            let taps = [("CY", q.cy as f64), ("CX", q.cx as f64)];
            let pipe = ctx.pipeline(&shader!("resize2d"), "main", &taps)?;
            let bufs = [inputs[0], &idx_t, &wts_t, outputs[0]];
            let d = dispatch_grid(ctx, "Resize", &pipe, &bufs, &q, p.n.div_ceil(WG))?;
            return Ok(Prepared::keeping(d, vec![idx_t, wts_t]));
        }
        let pipe = ctx.pipeline(&shader!("resize"), "main", &[])?;
        let bufs = [inputs[0], &idx_t, &wts_t, outputs[0]];
        let d = dispatch_grid(ctx, "Resize", &pipe, &bufs, &p, p.n.div_ceil(WG))?;
        Ok(Prepared::keeping(d, vec![idx_t, wts_t]))
    }
    /// Where only the trailing two dims are resized (NCHW images), batch and channels divide:
    /// each piece the same resize of fewer planes.
    fn divide(&self, inputs: &[&[usize]]) -> Option<Division> {
        let x = inputs.first()?;
        let r = x.len();
        if r < 3
            || (0..r - 2).any(|k| self.out_shape[k] != x[k])
            || self.coord == CoordMode::TfCropAndResize
        {
            return None;
        }
        let mut div = Division::leading(inputs, r - 2)?;
        let op = self.clone();
        div.part = Some(Box::new(move |piece: &[Range<usize>]| {
            let mut out_shape = op.out_shape.clone();
            for (k, p) in piece.iter().enumerate().take(r - 2) {
                out_shape[k] = p.len();
            }
            Box::new(Resize {
                out_shape,
                ..op.clone()
            }) as Box<dyn Op>
        }));
        Some(div)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let (taps, offs, counts) = self.taps(&x.shape)?;
        let st = strides(&x.shape);
        let r = x.shape.len();
        let n = numel(&self.out_shape);
        let total: usize = counts.iter().product();
        let mut data = Vec::with_capacity(n);
        for i in 0..n {
            let mut e = vec![EXTRAPOLATE; r];
            let mut rem = i;
            for k in (0..r).rev() {
                e[k] = taps[offs[k] + rem % self.out_shape[k]];
                rem /= self.out_shape[k];
            }
            if e.iter().any(|t| t.idx[0] < 0.0) {
                data.push(self.extrapolation_value);
                continue;
            }
            let mut acc = 0f64;
            for t in 0..total {
                let (mut q, mut w, mut off) = (t, 1f64, 0usize);
                for k in 0..r {
                    let j = q % counts[k];
                    q /= counts[k];
                    w *= e[k].w[j] as f64;
                    off += e[k].idx[j] as usize * st[k] as usize;
                }
                if w != 0.0 {
                    acc += w * x.data[off] as f64;
                }
            }
            data.push(acc as f32);
        }
        Ok(vec![Tensor {
            shape: self.out_shape.clone(),
            data,
        }])
    }
}

// ---- The graph node: ONNX `Resize` (scales or sizes from constant inputs) ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::DType;

#[derive(Clone, Debug, PartialEq)]
pub struct ResizeNode {
    pub mode: ResizeMode,
    pub coord: CoordMode,
    pub nearest: NearestMode,
    pub exclude_outside: bool,
    pub cubic_coeff_a: f32,
    pub extrapolation_value: f32,
    /// Cleared by `infer`, which expands scales and roi to every dim.
    pub axes: Option<Vec<i64>>,
    pub keep_aspect_ratio_policy: String,
    /// Per-dimension scale, filled by `infer` from `scales` or `sizes`.
    pub scales: Vec<f32>,
    pub roi: Vec<f32>,
}

impl ResizeNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<ResizeNode> {
        let a = n.attrs;
        let mode = match a.string("mode").as_deref() {
            None | Some("nearest") => ResizeMode::Nearest,
            Some("linear") => ResizeMode::Linear,
            Some("cubic") => ResizeMode::Cubic,
            Some(o) => return Err(format!("mode `{o}` (supported: nearest, linear, cubic)")),
        };
        let coord = match a.string("coordinate_transformation_mode").as_deref() {
            None | Some("half_pixel") => CoordMode::HalfPixel,
            Some("half_pixel_symmetric") => CoordMode::HalfPixelSymmetric,
            Some("pytorch_half_pixel") => CoordMode::PytorchHalfPixel,
            Some("align_corners") => CoordMode::AlignCorners,
            Some("asymmetric") => CoordMode::Asymmetric,
            Some("tf_crop_and_resize") => CoordMode::TfCropAndResize,
            Some(o) => return Err(format!("coordinate_transformation_mode `{o}`")),
        };
        let nearest = match a.string("nearest_mode").as_deref() {
            None | Some("round_prefer_floor") => NearestMode::RoundPreferFloor,
            Some("round_prefer_ceil") => NearestMode::RoundPreferCeil,
            Some("floor") => NearestMode::Floor,
            Some("ceil") => NearestMode::Ceil,
            Some(o) => return Err(format!("nearest_mode `{o}`")),
        };
        if n.flag("antialias") {
            n.unsupported("antialias=1");
        }
        let policy = a
            .string("keep_aspect_ratio_policy")
            .unwrap_or_else(|| "stretch".into());
        if !["stretch", "not_larger", "not_smaller"].contains(&policy.as_str()) {
            n.unsupported(format!("keep_aspect_ratio_policy `{policy}`"));
        }
        Ok(ResizeNode {
            mode,
            coord,
            nearest,
            exclude_outside: n.flag("exclude_outside"),
            cubic_coeff_a: a.float("cubic_coeff_a", -0.75),
            extrapolation_value: a.float("extrapolation_value", 0.0),
            axes: a.ints("axes"),
            keep_aspect_ratio_policy: policy,
            scales: vec![],
            roi: vec![],
        })
    }
}

impl GraphOp for ResizeNode {
    crate::node_kind!("Resize", host: 1, 2, 3);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        let rank = x.len();
        let ax = match &self.axes {
            Some(a) => cx.axes(a, rank)?,
            None => (0..rank).collect(),
        };
        let roi = cx.const_floats(1, "roi")?.unwrap_or_default();
        let scales = cx.const_floats(2, "scales")?.unwrap_or_default();
        let sizes = cx.const_ints(3, "sizes")?.unwrap_or_default();
        let mut sc = vec![1f32; rank];
        let mut out = x.to_vec();
        if !scales.is_empty() {
            if scales.len() != ax.len() {
                return Err(cx.err(format!("{} scales for {} axes", scales.len(), ax.len())));
            }
            for (k, &a) in ax.iter().enumerate() {
                if scales[k] <= 0.0 {
                    return Err(cx.err(format!("scale {} must be positive", scales[k])));
                }
                sc[a] = scales[k];
                out[a] = (x[a] as f32 * scales[k]).floor() as usize;
            }
        } else if !sizes.is_empty() {
            if sizes.len() != ax.len() {
                return Err(cx.err(format!("{} sizes for {} axes", sizes.len(), ax.len())));
            }
            let ratio: Vec<f32> = ax
                .iter()
                .enumerate()
                .map(|(k, &a)| sizes[k] as f32 / x[a] as f32)
                .collect();
            let keep = match self.keep_aspect_ratio_policy.as_str() {
                "not_larger" => Some(ratio.iter().cloned().fold(f32::INFINITY, f32::min)),
                "not_smaller" => Some(ratio.iter().cloned().fold(0.0, f32::max)),
                _ => None,
            };
            for (k, &a) in ax.iter().enumerate() {
                match keep {
                    Some(s) => {
                        sc[a] = s;
                        out[a] = (s * x[a] as f32).round() as usize;
                    }
                    None => {
                        sc[a] = ratio[k];
                        out[a] = sizes[k].max(0) as usize;
                    }
                }
            }
        } else {
            return Err(cx.err("either scales or sizes must be given"));
        }
        // roi: starts then ends for the listed axes; expand to all dims.
        let mut full_roi = vec![0f32; 2 * rank];
        for a in 0..rank {
            full_roi[rank + a] = 1.0;
        }
        if self.coord == CoordMode::TfCropAndResize {
            if roi.len() != 2 * ax.len() {
                return Err(cx.err(format!(
                    "roi has {} values; tf_crop_and_resize needs {}",
                    roi.len(),
                    2 * ax.len()
                )));
            }
            for (k, &a) in ax.iter().enumerate() {
                full_roi[a] = roi[k];
                full_roi[rank + a] = roi[ax.len() + k];
            }
        }
        self.scales = sc;
        self.roi = full_roi;
        self.axes = None;
        Ok(vec![(out, DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = Resize {
            mode: self.mode,
            coord: self.coord,
            nearest: self.nearest,
            scales: self.scales.clone(),
            roi: self.roi.clone(),
            extrapolation_value: self.extrapolation_value,
            cubic_coeff_a: self.cubic_coeff_a,
            exclude_outside: self.exclude_outside,
            out_shape: cx.out_shape(0).to_vec(),
        };
        Ok(vec![Kernel::new(op, [0])])
    }
}
