//! Resize: nearest (4 rounding modes) and linear (n-linear) over any dims, with every ONNX
//! coordinate transformation mode. The per-dim coordinate mapping is computed once here
//! (`taps`) and shared by the shader and the CPU twin.

use crate::error::{Error, Result};
use crate::gpu::{grid, Context};
use crate::graph::ir::{CoordMode, NearestMode, ResizeMode};
use crate::ops::layout::strides;
use crate::ops::{params_bytes, Op, Prepared};
use crate::shader;
use crate::tensor::{numel, GpuTensor, Tensor};

const WG: u32 = 64;
const MAX_RANK: usize = 8;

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
    pub out_shape: Vec<usize>,
}

/// One output coordinate's source: two input indices and their weights; `i0 < 0` = extrapolate.
type Tap = [f32; 4];

impl Resize {
    fn source_coord(&self, k: usize, x: usize, len_in: usize, len_out: usize) -> f32 {
        let s = self.scales[k];
        let x = x as f32;
        let (li, lo) = (len_in as f32, len_out as f32);
        match self.coord {
            CoordMode::HalfPixel => (x + 0.5) / s - 0.5,
            CoordMode::HalfPixelSymmetric => {
                let adjustment = lo / (s * li);
                let center = li / 2.0;
                let offset = center * (1.0 - adjustment);
                offset + (x + 0.5) / s - 0.5
            }
            CoordMode::PytorchHalfPixel => {
                if len_out > 1 {
                    (x + 0.5) / s - 0.5
                } else {
                    0.0
                }
            }
            CoordMode::AlignCorners => {
                if len_out == 1 {
                    0.0
                } else {
                    x * (li - 1.0) / (lo - 1.0)
                }
            }
            CoordMode::Asymmetric => x / s,
            CoordMode::TfCropAndResize => {
                let r = self.scales.len();
                let (a, b) = (self.roi[k], self.roi[r + k]);
                if len_out > 1 {
                    a * (li - 1.0) + x * (b - a) * (li - 1.0) / (lo - 1.0)
                } else {
                    0.5 * (a + b) * (li - 1.0)
                }
            }
        }
    }

    /// The taps of every output coordinate of every dim, concatenated, and each dim's offset.
    pub fn taps(&self, input: &[usize]) -> Result<(Vec<Tap>, Vec<usize>)> {
        let r = input.len();
        if self.scales.len() != r || self.out_shape.len() != r || (self.coord == CoordMode::TfCropAndResize && self.roi.len() != 2 * r) {
            return Err(Error::shape("Resize", "input", format!("rank {} (scales {:?})", self.scales.len(), self.scales), format!("{input:?}")));
        }
        let mut taps = Vec::new();
        let mut offs = Vec::new();
        for k in 0..r {
            offs.push(taps.len());
            let (li, lo) = (input[k], self.out_shape[k]);
            let identity = li == lo && self.scales[k] == 1.0 && self.coord != CoordMode::TfCropAndResize;
            for x in 0..lo {
                if identity {
                    taps.push([x as f32, x as f32, 1.0, 0.0]);
                    continue;
                }
                let c = self.source_coord(k, x, li, lo);
                let max = (li - 1) as f32;
                if self.coord == CoordMode::TfCropAndResize && (c < 0.0 || c > max) {
                    taps.push([-1.0, -1.0, 0.0, 0.0]);
                    continue;
                }
                match self.mode {
                    ResizeMode::Nearest => {
                        let f = c.floor();
                        let frac = c - f;
                        let v = match self.nearest {
                            NearestMode::RoundPreferFloor => if frac == 0.5 { f } else { c.round() },
                            NearestMode::RoundPreferCeil => if frac == 0.5 { f + 1.0 } else { c.round() },
                            NearestMode::Floor => f,
                            NearestMode::Ceil => c.ceil(),
                        };
                        let i = v.clamp(0.0, max);
                        taps.push([i, i, 1.0, 0.0]);
                    }
                    ResizeMode::Linear => {
                        let c = c.clamp(0.0, max);
                        let i0 = c.floor();
                        let i1 = (i0 + 1.0).min(max);
                        let w1 = c - i0;
                        taps.push([i0, i1, 1.0 - w1, w1]);
                    }
                }
            }
        }
        Ok((taps, offs))
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    rank: u32,
    extrapolation: f32,
    _pad: u32,
    out_shape: [u32; MAX_RANK],
    in_strides: [u32; MAX_RANK],
    offsets: [u32; MAX_RANK],
}

impl Op for Resize {
    fn name(&self) -> &str {
        "Resize"
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        crate::ops::expect_inputs("Resize", inputs.len(), 1, 1)?;
        if inputs[0].len() > MAX_RANK {
            return Err(Error::shape("Resize", "input", format!("rank <= {MAX_RANK}"), format!("{:?}", inputs[0])));
        }
        self.taps(inputs[0])?;
        Ok(vec![self.out_shape.clone()])
    }
    fn prepare(&self, ctx: &Context, inputs: &[&GpuTensor], outputs: &[&GpuTensor]) -> Result<Prepared> {
        let x = &inputs[0].shape;
        let (taps, offs) = self.taps(x)?;
        let flat: Vec<f32> = taps.iter().flatten().copied().collect();
        let taps_t = ctx.upload(&Tensor { shape: vec![flat.len()], data: flat })?;
        let st = strides(x);
        let mut p = Params {
            n: outputs[0].numel() as u32,
            rank: x.len() as u32,
            extrapolation: self.extrapolation_value,
            _pad: 0,
            out_shape: [1; MAX_RANK],
            in_strides: [0; MAX_RANK],
            offsets: [0; MAX_RANK],
        };
        for k in 0..x.len() {
            p.out_shape[k] = self.out_shape[k] as u32;
            p.in_strides[k] = st[k] as u32;
            p.offsets[k] = offs[k] as u32;
        }
        let pipe = ctx.pipeline(&shader!("resize"), "main", &[])?;
        let d = ctx.dispatch("Resize", &pipe, &[inputs[0], &taps_t, outputs[0]], &params_bytes(&p), grid(p.n.div_ceil(WG)))?;
        Ok(Prepared { dispatches: vec![d], keep: vec![taps_t] })
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let (taps, offs) = self.taps(&x.shape)?;
        let st = strides(&x.shape);
        let r = x.shape.len();
        let n = numel(&self.out_shape);
        let mut data = Vec::with_capacity(n);
        for i in 0..n {
            let mut coord = vec![0usize; r];
            let mut rem = i;
            for k in (0..r).rev() {
                coord[k] = rem % self.out_shape[k];
                rem /= self.out_shape[k];
            }
            let e: Vec<Tap> = (0..r).map(|k| taps[offs[k] + coord[k]]).collect();
            if e.iter().any(|t| t[0] < 0.0) {
                data.push(self.extrapolation_value);
                continue;
            }
            let mut acc = 0f64;
            for t in 0..(1usize << r) {
                let mut w = 1f64;
                let mut off = 0usize;
                for k in 0..r {
                    let hi = (t >> k) & 1 == 1;
                    w *= if hi { e[k][3] } else { e[k][2] } as f64;
                    off += (if hi { e[k][1] } else { e[k][0] }) as usize * st[k] as usize;
                }
                if w != 0.0 {
                    acc += w * x.data[off] as f64;
                }
            }
            data.push(acc as f32);
        }
        Ok(vec![Tensor { shape: self.out_shape.clone(), data }])
    }
}
