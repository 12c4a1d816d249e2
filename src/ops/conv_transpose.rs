//! Transposed 2-D convolution (ONNX `ConvTranspose`), NCHW, with the conv epilogue (bias,
//! activation, residual add).
//!
//! Inputs, in order: `x` [N, Cin, H, W], `w` [Cin, Cout/groups, KH, KW], then `bias` [Cout] when
//! `bias` is set, then `residual` (the output's shape) when `epilogue.residual` is set.
//!
//! Output size per axis (ONNX):
//! `stride * (in - 1) + output_padding + (k - 1) * dilation + 1 - pad_begin - pad_end`;
//! with `output_shape` set, the pads are derived from it instead (SAME_UPPER puts the odd
//! pixel at the end, otherwise at the begin, as ONNX specifies).
//!
//! Kernel choice (`ConvTranspose2d::kernel_for`):
//! - **k2s2** (`conv_transpose2d_k2s2.wgsl`): 2x2 kernel, stride 2, dilation 1, groups 1, every
//!   output pixel covered by an input (output_padding <= end pad): each output pixel has exactly
//!   one contributing input pixel; an invocation reads one input pixel and writes its 2x2 block
//!   for 4 output channels from weights prepacked at prepare time.
//! - **s2** (`conv_transpose2d_s2.wgsl`): stride 2, dilation 1, groups 1, any kernel size, pads
//!   and output padding (the decoder's 3x3 upsampling): an invocation computes a 2x2 output quad
//!   (the 4 stride phases, each looping only over its own taps) for 4 output channels from the
//!   same prepacked weights.
//! - **direct** (`conv_transpose2d_direct.wgsl`): gather form, any parameters, deterministic.
//!
//! Weights must hold their values when `prepare` is called (the k2s2 and s2 kernels pack them
//! then).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::conv::{ConvParams, Epilogue, PackParams};
use crate::ops::{check_output, dispatch_grid, non_empty, shapes, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{dims4, DType, GpuTensor, Tensor};

/// Which shader computes a transposed convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvTransposeKernel {
    Direct,
    K2S2,
    S2,
    /// Output = 2 x input with k3 / pads 1 / output_padding 1 or k2 / pads 0, no residual: a
    /// dense conv over the input to the 4 stride phases' channels (2x2 taps or 1x1, weights
    /// rearranged at prepare time, bias and activation in its epilogue), then
    /// pixel_shuffle2x2.wgsl interleaves the phases. The conv runs on the fast conv kernels.
    Phases,
}

/// ONNX `ConvTranspose` attributes. `pads` is [top, left, bottom, right] (ONNX's
/// [x1_begin, x2_begin, x1_end, x2_end]); ignored when `output_shape` is set.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvTranspose2d {
    pub stride: [usize; 2],
    pub dilation: [usize; 2],
    pub pads: [usize; 4],
    pub output_padding: [usize; 2],
    /// ONNX `output_shape` (spatial [OH, OW]): pads are derived from it.
    pub output_shape: Option<[usize; 2]>,
    /// With `output_shape`: ONNX `auto_pad == SAME_UPPER` (extra padding at the end).
    pub same_upper: bool,
    pub groups: usize,
    pub bias: bool,
    pub epilogue: Epilogue,
    /// Forces a kernel (tests, benchmarks); `None` picks per shape.
    pub kernel: Option<ConvTransposeKernel>,
}

impl Default for ConvTranspose2d {
    fn default() -> Self {
        ConvTranspose2d {
            stride: [1, 1],
            dilation: [1, 1],
            pads: [0; 4],
            output_padding: [0; 2],
            output_shape: None,
            same_upper: false,
            groups: 1,
            bias: false,
            epilogue: Epilogue::none(),
            kernel: None,
        }
    }
}

crate::wgsl_struct! {
    /// pixel_shuffle2x2's uniform block.
    pub(crate) struct ShuffleParams {
        /// N * C * H * W / 4
        n4: u32,
        c: u32,
        h: u32,
        w4: u32,
    }
}

const OP: &str = "ConvTranspose";

impl ConvTranspose2d {
    /// Validates attributes and shapes; returns ([N, Cout, OH, OW], resolved pads [t, l, b, r]).
    pub fn resolve(&self, x: &[usize], w: &[usize]) -> Result<([usize; 4], [usize; 4])> {
        let [n, cin, h, wd] = dims4(x, OP, "x")?;
        let [wcin, cout_g, kh, kw] = dims4(w, OP, "w")?;
        non_empty(OP, "x", x)?;
        non_empty(OP, "w", w)?;
        if self.groups == 0 || self.stride.contains(&0) || self.dilation.contains(&0) {
            return Err(Error::invalid(
                OP,
                format!("groups, strides and dilations must be >= 1, got {self:?}"),
            ));
        }
        if wcin != cin || cin % self.groups != 0 {
            return Err(Error::shape(
                OP,
                "w",
                format!(
                    "[Cin = {cin} (divisible by groups {}), Cout/groups, KH, KW]",
                    self.groups
                ),
                format!("{w:?}"),
            ));
        }
        for a in 0..2 {
            if self.output_padding[a] >= self.stride[a].max(self.dilation[a]) {
                return Err(Error::invalid(
                    OP,
                    format!(
                        "output_padding {:?} must be smaller than stride or dilation",
                        self.output_padding
                    ),
                ));
            }
        }
        let ins = [h, wd];
        let ks = [kh, kw];
        // Full (unpadded) extent per axis.
        let full: Vec<usize> = (0..2)
            .map(|a| {
                self.stride[a] * (ins[a] - 1)
                    + self.output_padding[a]
                    + (ks[a] - 1) * self.dilation[a]
                    + 1
            })
            .collect();
        let pads = match self.output_shape {
            None => self.pads,
            Some(os) => {
                let mut p = [0; 4];
                for a in 0..2 {
                    if os[a] == 0 || os[a] > full[a] {
                        return Err(Error::shape(
                            OP,
                            "output_shape",
                            format!("1..={} along axis {a}", full[a]),
                            format!("{os:?}"),
                        ));
                    }
                    let total = full[a] - os[a];
                    let (b, e) = if self.same_upper {
                        (total / 2, total - total / 2)
                    } else {
                        (total - total / 2, total / 2)
                    };
                    p[a] = b;
                    p[a + 2] = e;
                }
                p
            }
        };
        let mut out = [n, cout_g * self.groups, 0, 0];
        for a in 0..2 {
            let cut = pads[a] + pads[a + 2];
            if cut >= full[a] {
                return Err(Error::shape(
                    OP,
                    "x",
                    format!("pads {pads:?} smaller than the output extent {full:?}"),
                    format!("{x:?}"),
                ));
            }
            out[2 + a] = full[a] - cut;
        }
        Ok((out, pads))
    }

    /// The kernel `prepare` uses for these shapes.
    pub fn kernel_for(
        &self,
        w: &[usize],
        out: [usize; 4],
        pads: [usize; 4],
        x: &[usize],
    ) -> ConvTransposeKernel {
        let s2 = w.len() == 4
            && x.len() == 4
            && self.stride == [2, 2]
            && self.dilation == [1, 1]
            && self.groups == 1;
        let k2s2 = s2
            && w[2] == 2
            && w[3] == 2
            && out[2] + pads[0] <= 2 * x[2]
            && out[3] + pads[1] <= 2 * x[3];
        let doubles = s2 && out[2] == 2 * x[2] && out[3] == 2 * x[3];
        let phases = doubles
            && self.epilogue.residual.is_none()
            && x[3] % 4 == 0
            && ((w[2] == 3 && w[3] == 3 && pads == [1, 1, 1, 1])
                || (w[2] == 2 && w[3] == 2 && pads == [0; 4]));
        use ConvTransposeKernel::*;
        match self.kernel {
            Some(Phases) if phases => Phases,
            None if phases => Phases,
            Some(K2S2) if k2s2 => K2S2,
            Some(S2) if s2 => S2,
            Some(_) => Direct,
            None if k2s2 => K2S2,
            None if s2 => S2,
            None => Direct,
        }
    }
}

impl ConvTranspose2d {
    /// The `Phases` kernel: output pixel (2 m + a, 2 n + b) is a conv of the input at
    /// (m + dy, n + dx), dy, dx in {0, 1}, with the taps of phase (a, b): k3 / pad 1 maps
    /// (a, dy) to ky = [[1, -], [2, 0]][a][dy] (`-`: no tap), k2 / pad 0 has the single tap
    /// ky = a at dy = 0 (a 1x1 conv). Both axes alike.
    fn prepare_phases(
        &self,
        ctx: &Context,
        [x, w, bias, y]: [&GpuTensor; 4],
        mut keep: Vec<GpuTensor>,
    ) -> Result<Prepared> {
        let [n, cin, h, wd] = dims4(&x.shape, OP, "x")?;
        let [_, cout, k, _] = dims4(&w.shape, OP, "w")?;
        let wt = ctx.download(w)?;
        let b = ctx.download(bias)?;
        let taps = if k == 3 { 2 } else { 1 };
        let tap = |a: usize, d: usize| -> Option<usize> {
            match (k, a, d) {
                (3, 0, 0) => Some(1),
                (3, 1, 0) => Some(2),
                (3, 1, 1) => Some(0),
                (2, a, 0) => Some(a),
                _ => None,
            }
        };
        // conv weights [4 Cout, Cin, taps, taps], output channel (2 a + b) Cout + co
        let mut cw = Tensor::zeros(&[4 * cout, cin, taps, taps]);
        for a in 0..2 {
            for bb in 0..2 {
                for co in 0..cout {
                    let oc = (2 * a + bb) * cout + co;
                    for ci in 0..cin {
                        for dy in 0..taps {
                            for dx in 0..taps {
                                if let (Some(ky), Some(kx)) = (tap(a, dy), tap(bb, dx)) {
                                    cw.data[((oc * cin + ci) * taps + dy) * taps + dx] =
                                        wt.data[((ci * cout + co) * k + ky) * k + kx];
                                }
                            }
                        }
                    }
                }
            }
        }
        let cb = Tensor {
            shape: vec![4 * cout],
            data: (0..4).flat_map(|_| b.data.iter().copied()).collect(),
        };
        let conv = crate::ops::conv::Conv2d {
            pads: if taps == 2 { [0, 0, 1, 1] } else { [0; 4] },
            bias: true,
            epilogue: self.epilogue,
            ..Default::default()
        };
        let (cw, cb) = (ctx.upload(&cw)?, ctx.upload(&cb)?);
        let t = ctx.empty(&[n, 4 * cout, h, wd], DType::F32)?;
        let mut prepared = conv.prepare(ctx, &[x, &cw, &cb], &[&t])?;
        for d in &mut prepared.dispatches {
            d.label = format!("ConvTranspose phases: {}", d.label);
        }
        let n4 = (n * cout * h * wd / 4) as u32;
        let params = ShuffleParams {
            n4,
            c: cout as u32,
            h: h as u32,
            w4: (wd / 4) as u32,
        };
        let pipe = ctx.pipeline(&shader!("pixel_shuffle2x2"), "main", &[])?;
        prepared.dispatches.push(dispatch_grid(
            ctx,
            "ConvTranspose phases: pixel shuffle",
            &pipe,
            &[&t, y],
            &params,
            n4.div_ceil(64),
        )?);
        keep.extend([cw, cb, t]);
        prepared.keep.extend(keep);
        Ok(prepared)
    }
}

impl Op for ConvTranspose2d {
    fn name(&self) -> &str {
        OP
    }

    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        self.epilogue.expect_inputs(OP, self.bias, inputs.len())?;
        let (out, _) = self.resolve(inputs[0], inputs[1])?;
        self.epilogue
            .check_conv_extras(OP, self.bias, inputs, out)?;
        Ok(vec![out.to_vec()])
    }

    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let out = self.output_shapes(&shapes(inputs))?;
        check_output(OP, outputs, &out[0])?;
        let (x, w, y) = (inputs[0], inputs[1], outputs[0]);
        let (os, pads) = self.resolve(&x.shape, &w.shape)?;
        let xs = dims4(&x.shape, OP, "x")?;
        let ws = dims4(&w.shape, OP, "w")?;
        let (act, res, alpha, beta) = self.epilogue.codes(OP)?;
        let mut keep = Vec::new();
        let bias = if self.bias {
            inputs[2].clone()
        } else {
            let z = ctx.upload(&Tensor::zeros(&[os[1]]))?;
            keep.push(z.clone());
            z
        };
        let resid = if self.epilogue.residual.is_some() {
            inputs[inputs.len() - 1]
        } else {
            x
        };
        let u = |v: usize| v as u32;
        let mut p = ConvParams {
            n: u(xs[0]),
            cin: u(xs[1]),
            h: u(xs[2]),
            w: u(xs[3]),
            cout: u(os[1]),
            oh: u(os[2]),
            ow: u(os[3]),
            groups: u(self.groups),
            kh: u(ws[2]),
            kw: u(ws[3]),
            sh: u(self.stride[0]),
            sw: u(self.stride[1]),
            dh: u(self.dilation[0]),
            dw: u(self.dilation[1]),
            pt: u(pads[0]),
            pl: u(pads[1]),
            cin_g: u(xs[1] / self.groups),
            cout_g: u(ws[1]),
            alpha,
            beta,
            ..Default::default()
        };
        let wg = 64u32;
        let consts = [("ACT", act as f64), ("RES", res as f64), ("WG", wg as f64)];
        let kernel = self.kernel_for(&w.shape, os, pads, &x.shape);
        if kernel == ConvTransposeKernel::Phases {
            return self.prepare_phases(ctx, [x, w, &bias, y], keep);
        }
        let d = match kernel {
            ConvTransposeKernel::Direct => {
                p.total = u(os.iter().product());
                let pipe = ctx.pipeline(&shader!("conv_transpose2d_direct"), "main", &consts)?;
                dispatch_grid(
                    ctx,
                    "ConvTranspose direct",
                    &pipe,
                    &[x, w, &bias, resid, y],
                    &p,
                    p.total.div_ceil(wg),
                )?
            }
            ConvTransposeKernel::Phases => unreachable!("prepared above"),
            ConvTransposeKernel::K2S2 => {
                p.blocks = u(os[1].div_ceil(4));
                p.chunks = u(xs[2] * xs[3]).div_ceil(wg);
                p.total = u(xs[0]) * p.blocks * p.chunks;
                let packed = pack_weights(ctx, w, ws)?;
                keep.push(packed.clone());
                let pipe = ctx.pipeline(&shader!("conv_transpose2d_k2s2"), "main", &consts)?;
                dispatch_grid(
                    ctx,
                    "ConvTranspose k2s2",
                    &pipe,
                    &[x, &packed, &bias, resid, y],
                    &p,
                    p.total,
                )?
            }
            ConvTransposeKernel::S2 => {
                p.blocks = u(os[1].div_ceil(4));
                p.chunks = u(os[2].div_ceil(2) * os[3].div_ceil(2)).div_ceil(wg);
                p.total = u(xs[0]) * p.blocks * p.chunks;
                let packed = pack_weights(ctx, w, ws)?;
                keep.push(packed.clone());
                // 3x3: the entry that shares input loads between taps, specialized on the
                // pads' parity (which window cell feeds which tap).
                let pipe = if ws[2] == 3 && ws[3] == 3 {
                    let e = |pad: usize| (2 - pad % 2) as f64;
                    let k3 = [
                        consts[0],
                        consts[1],
                        consts[2],
                        ("EY", e(pads[0])),
                        ("EX", e(pads[1])),
                    ];
                    ctx.pipeline(&shader!("conv_transpose2d_s2"), "main_k3", &k3)?
                } else {
                    ctx.pipeline(&shader!("conv_transpose2d_s2"), "main", &consts)?
                };
                dispatch_grid(
                    ctx,
                    "ConvTranspose s2",
                    &pipe,
                    &[x, &packed, &bias, resid, y],
                    &p,
                    p.total,
                )?
            }
        };
        Ok(Prepared {
            dispatches: vec![d],
            keep,
        })
    }

    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        self.output_shapes(&shapes(inputs))?;
        let (x, w) = (inputs[0], inputs[1]);
        let (os, pads) = self.resolve(&x.shape, &w.shape)?;
        let [n, cin, h, wd] = dims4(&x.shape, OP, "x")?;
        let [_, cout_g, kh, kw] = dims4(&w.shape, OP, "w")?;
        let [_, cout, oh, ow] = os;
        let cin_g = cin / self.groups;
        // Scatter form (the shader gathers): an independent formulation of the same sum.
        let mut acc = vec![0f64; os.iter().product()];
        for b in 0..n {
            for ci in 0..cin {
                let g = ci / cin_g;
                for iy in 0..h {
                    for ix in 0..wd {
                        let xv = x.data[((b * cin + ci) * h + iy) * wd + ix] as f64;
                        for cog in 0..cout_g {
                            let co = g * cout_g + cog;
                            for ky in 0..kh {
                                let oy = (iy * self.stride[0] + ky * self.dilation[0]) as isize
                                    - pads[0] as isize;
                                if oy < 0 || oy >= oh as isize {
                                    continue;
                                }
                                for kx in 0..kw {
                                    let ox = (ix * self.stride[1] + kx * self.dilation[1]) as isize
                                        - pads[1] as isize;
                                    if ox < 0 || ox >= ow as isize {
                                        continue;
                                    }
                                    let wv =
                                        w.data[((ci * cout_g + cog) * kh + ky) * kw + kx] as f64;
                                    acc[((b * cout + co) * oh + oy as usize) * ow + ox as usize] +=
                                        xv * wv;
                                }
                            }
                        }
                    }
                }
            }
        }
        let bias = self.bias.then(|| inputs[2]);
        let resid = self.epilogue.residual.map(|_| inputs[inputs.len() - 1]);
        let plane = oh * ow;
        let data = acc
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let co = (i / plane) % cout;
                let v = v as f32 + bias.map_or(0.0, |t| t.data[co]);
                self.epilogue.apply(v, resid.map_or(0.0, |t| t.data[i]))
            })
            .collect();
        Ok(vec![Tensor {
            shape: os.to_vec(),
            data,
        }])
    }
}

/// Packs [Cin, Cout, KH, KW] weights into [ceil(Cout/4)][Cin][KH*KW][4] on the GPU, now.
fn pack_weights(ctx: &Context, w: &GpuTensor, ws: [usize; 4]) -> Result<GpuTensor> {
    let [cin, cout, kh, kw] = ws;
    let total = cout.div_ceil(4) * cin * kh * kw * 4;
    let packed = ctx.empty(&[total], DType::F32)?;
    let pp = PackParams {
        cout: cout as u32,
        cin: cin as u32,
        khw: (kh * kw) as u32,
        total: total as u32,
    };
    // conv2d_pack.wgsl, reading the [Cin, Cout, ...] order.
    let pipe = ctx.pipeline(&shader!("conv2d_pack"), "main", &[("TRANSPOSE", 1.0)])?;
    let d = dispatch_grid(
        ctx,
        "ConvTranspose pack weights",
        &pipe,
        &[w, &packed],
        &pp,
        (total as u32).div_ceil(64),
    )?;
    ctx.run(&[d])?;
    Ok(packed)
}

// ---- The graph node: ONNX `ConvTranspose` (1-D and 2-D) ----

use crate::ops::conv::conv_kernel;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::window::{AutoPad, Window};

#[derive(Clone, Debug, PartialEq)]
pub struct ConvTransposeNode {
    pub w: Window,
    pub group: usize,
    pub output_padding: Vec<usize>,
    /// Cleared by `infer`, which turns it into pads and output padding.
    pub output_shape: Vec<usize>,
}

impl ConvTransposeNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<ConvTransposeNode> {
        Ok(ConvTransposeNode {
            w: Window::from_onnx(n),
            group: n.attrs.int("group", 1).max(1) as usize,
            output_padding: n.sizes("output_padding"),
            output_shape: n.sizes("output_shape"),
        })
    }
}

impl GraphOp for ConvTransposeNode {
    crate::node_kind!("ConvTranspose");

    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let (x, k) = (cx.shape(0)?, cx.shape(1)?);
        let group = self.group;
        if x.len() < 3 || k.len() != x.len() || x[1] != k[0] || k[0] % group != 0 {
            return Err(cx.err(format!("input {x:?} and weight {k:?} do not fit (weight is (C, M/group, k...)), group={group}")));
        }
        let n = x.len() - 2;
        let auto = self.w.auto_pad;
        self.w.resolve(cx, &x[2..], Some(&k[2..]), true)?;
        if self.output_padding.is_empty() {
            self.output_padding = vec![0; n];
        }
        let (w, output_padding) = (&mut self.w, &mut self.output_padding);
        let mut out = vec![x[0], k[1] * group];
        let want: Vec<usize> = if self.output_shape.len() == n + 2 {
            self.output_shape[2..].to_vec()
        } else {
            self.output_shape.clone()
        };
        for i in 0..n {
            let ek = w.extent(i) as i64;
            let full = w.strides[i] as i64 * (x[2 + i] as i64 - 1) + output_padding[i] as i64 + ek;
            let target = if !want.is_empty() {
                Some(want[i] as i64)
            } else if matches!(auto, AutoPad::SameUpper | AutoPad::SameLower) {
                Some((x[2 + i] * w.strides[i]) as i64)
            } else {
                None
            };
            if let Some(t) = target {
                // A target past the full output is reached with extra output padding (those
                // cells get no kernel contribution, as onnxruntime computes).
                if t > full {
                    output_padding[i] += (t - full) as usize;
                }
                let total = (full - t).max(0) as usize;
                let (b, e) = if auto == AutoPad::SameUpper {
                    (total / 2, total - total / 2)
                } else {
                    (total - total / 2, total / 2)
                };
                w.pads[i] = b;
                w.pads[i + n] = e;
            }
            let o = full.max(target.unwrap_or(0)) - (w.pads[i] + w.pads[i + n]) as i64;
            if o <= 0 {
                return Err(cx.err("output would be empty"));
            }
            out.push(o as usize);
        }
        w.auto_pad = AutoPad::NotSet;
        self.output_shape.clear();
        Ok(vec![(out, DType::F32)])
    }

    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let n = cx.shape(0)?.len() - 2;
        if n > 2 {
            return Err(cx.err(format!("{n}-D transposed convolution (only 1-D and 2-D)")));
        }
        // Pads were resolved by `infer` (output_shape and auto_pad included).
        let (pads, stride, dilation) = self.w.as_2d();
        let op = &self.output_padding;
        let ct = ConvTranspose2d {
            stride,
            dilation,
            pads,
            output_padding: if n == 2 { [op[0], op[1]] } else { [0, op[0]] },
            output_shape: None,
            same_upper: false,
            groups: self.group,
            bias: cx.has(2),
            epilogue: Epilogue::none(),
            // The fast kernels pack the weights at prepare time (the phase path the bias too),
            // so run-time weights take the direct kernel, a run-time bias the s2 one.
            kernel: if !cx.is_const(1) {
                Some(ConvTransposeKernel::Direct)
            } else if cx.has(2) && !cx.is_const(2) {
                Some(ConvTransposeKernel::S2)
            } else {
                None
            },
        };
        Ok(vec![conv_kernel(ct, cx)])
    }
}
