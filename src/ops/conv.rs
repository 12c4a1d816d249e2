//! 2-D convolution (ONNX `Conv`), NCHW, with a fused epilogue (bias, activation, residual add).
//!
//! Inputs, in order: `x` [N, Cin, H, W], `w` [Cout, Cin/groups, KH, KW], then `bias` [Cout] when
//! `bias` is set, then `residual` (the output's shape) when `epilogue.residual` is set.
//!
//! Kernel choice (`Conv2d::kernel_for`), made once in `prepare` from the attributes and shapes:
//! - `groups > 1` (depthwise included) -> **grouped** (`conv2d_grouped.wgsl`): 4 output pixels per
//!   invocation, the channel uniform across the workgroup.
//! - 3x3, stride 1, dilation 1, pad-left 1, W % 4 == 0 -> **k3** (`conv2d_k3.wgsl`): hand-unrolled,
//!   2 output rows x 8 pixels x 4 output channels per invocation, input rows read as vec4 windows
//!   reused across taps, weights in the 64 KiB uniform block (Cout split over several dispatches
//!   when they do not fit).
//! - other stride-1 dense convs on vec4 rows (pad-left <= 4, KW <= pad-left + 5; 1x1 included)
//!   -> **row8** (`conv2d_row8.wgsl`): the same scheme, 1 row x 8 pixels x 4 channels, tap loops
//!   specialized by override constants. A 1x1 conv here is a register-tiled matmul
//!   (weights [Cout/4][Cin][4] times the input's [Cin, H*W]) with no im2col copy.
//! - any other dense conv (strides, dilations, odd widths) -> **tiled** (`conv2d_tiled.wgsl`):
//!   4 output channels x 4 output pixels per invocation, vec4 weight loads from weights prepacked
//!   on the GPU into [Cout/4][Cin][KH][KW][4]; KH, KW specialized.
//! - **direct** (`conv2d_direct.wgsl`): one output per invocation, any parameters: the reference
//!   the fast kernels are measured against, selectable through `Conv2d::kernel`.
//!
//! Why these shapes (lavapipe, measured in docs/performance.md): llvmpipe runs a storage-buffer
//! load as a loop over the SIMD lanes with a bounds branch per component, while a uniform-block
//! load with a lane-varying index is one vector gather; so the fast kernels load whole vec4s,
//! reuse every loaded value across many FMAs and keep weights in the uniform block. None of the
//! kernels uses workgroup memory or barriers, so the same variants serve CPU adapters (where a
//! barrier is a coroutine switch) and GPUs; only the workgroup size may differ per adapter
//! (`ctx.is_cpu()`, `workgroup`).
//!
//! Weights must hold their values when `prepare` is called: the tiled kernel packs them then (on
//! the GPU) and the k3 / row8 kernels read them back once to build their uniform blocks.

use crate::error::{Error, Result};
use crate::gpu::{grid, Context, Pipeline};
use crate::ops::elementwise::Unary;
use crate::ops::{check_output, expect_inputs, non_empty, params_bytes, Op, Prepared};
use crate::shader;
use crate::tensor::{dims4, DType, GpuTensor, Tensor};
use std::sync::Arc;

/// Where a fused residual add goes relative to the activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Residual {
    /// y = act(conv + bias + r): the ONNX `Conv -> Add -> Relu` order.
    BeforeActivation,
    /// y = act(conv + bias) + r: `Conv -> Relu -> Add`.
    AfterActivation,
}

/// The fused tail of conv / conv-transpose / matmul: optional activation and residual add,
/// applied after the bias.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Epilogue {
    /// `Relu`, `LeakyRelu`, `Clip` or `Identity`; other activations are rejected by `prepare`
    /// (run them as a separate `Unary`).
    pub activation: Option<Unary>,
    pub residual: Option<Residual>,
}

impl Epilogue {
    pub fn none() -> Epilogue {
        Epilogue::default()
    }
    pub fn act(a: Unary) -> Epilogue {
        Epilogue {
            activation: Some(a),
            residual: None,
        }
    }

    /// Override constants and uniform parameters (ACT, RES, alpha, beta) for the shaders.
    pub(crate) fn codes(&self, op: &str) -> Result<(u32, u32, f32, f32)> {
        let (act, alpha, beta) = match self.activation {
            None | Some(Unary::Identity) => (0, 0.0, 0.0),
            Some(Unary::Relu) => (1, 0.0, 0.0),
            Some(Unary::LeakyRelu { alpha }) => (2, alpha, 0.0),
            Some(Unary::Clip { min, max }) => (3, min, max),
            Some(other) => {
                return Err(Error::invalid(
                    op,
                    format!(
                        "fused activation {other:?} is not supported (Relu, LeakyRelu, Clip are)"
                    ),
                ))
            }
        };
        let res = match self.residual {
            None => 0,
            Some(Residual::BeforeActivation) => 1,
            Some(Residual::AfterActivation) => 2,
        };
        Ok((act, res, alpha, beta))
    }

    /// The CPU twin of the shaders' `epilogue(v + bias, idx)`; `r` is the residual value.
    pub fn apply(&self, v: f32, r: f32) -> f32 {
        let mut o = v;
        if self.residual == Some(Residual::BeforeActivation) {
            o += r;
        }
        if let Some(a) = self.activation {
            o = a.apply(o);
        }
        if self.residual == Some(Residual::AfterActivation) {
            o += r;
        }
        o
    }
}

/// Which shader computes a convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvKernel {
    Direct,
    Tiled,
    Row8,
    K3,
    Grouped,
}

/// ONNX `Conv` attributes. `pads` is [top, left, bottom, right], i.e. ONNX's
/// [x1_begin, x2_begin, x1_end, x2_end] for 2-D (resolve `auto_pad` with [`same_pads`] first).
#[derive(Clone, Debug, PartialEq)]
pub struct Conv2d {
    pub stride: [usize; 2],
    pub dilation: [usize; 2],
    pub pads: [usize; 4],
    pub groups: usize,
    /// Input 2 is a bias [Cout].
    pub bias: bool,
    pub epilogue: Epilogue,
    /// Forces a kernel (tests, benchmarks); `None` picks per shape and adapter.
    pub kernel: Option<ConvKernel>,
}

impl Default for Conv2d {
    fn default() -> Self {
        Conv2d {
            stride: [1, 1],
            dilation: [1, 1],
            pads: [0; 4],
            groups: 1,
            bias: false,
            epilogue: Epilogue::none(),
            kernel: None,
        }
    }
}

/// Pads for ONNX `auto_pad` SAME_UPPER (`upper`) / SAME_LOWER along one axis: output = ceil(in / stride).
/// Returns (begin, end).
pub fn same_pads(
    input: usize,
    kernel: usize,
    stride: usize,
    dilation: usize,
    upper: bool,
) -> (usize, usize) {
    let out = input.div_ceil(stride.max(1));
    let ek = (kernel.max(1) - 1) * dilation + 1;
    let total = ((out.saturating_sub(1)) * stride + ek).saturating_sub(input);
    if upper {
        (total / 2, total - total / 2)
    } else {
        (total - total / 2, total / 2)
    }
}

/// The uniform block every conv shader reads (same layout in all conv2d_*.wgsl files).
#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct ConvParams {
    pub n: u32,
    pub cin: u32,
    pub h: u32,
    pub w: u32,
    pub cout: u32,
    pub oh: u32,
    pub ow: u32,
    pub groups: u32,
    pub kh: u32,
    pub kw: u32,
    pub sh: u32,
    pub sw: u32,
    pub dh: u32,
    pub dw: u32,
    pub pt: u32,
    pub pl: u32,
    pub cin_g: u32,
    pub cout_g: u32,
    pub blocks: u32,
    pub chunks: u32,
    pub alpha: f32,
    pub beta: f32,
    pub total: u32,
    pub owb: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct PackParams {
    cout: u32,
    cin: u32,
    khw: u32,
    total: u32,
}

/// Output pixels per invocation in the tiled and grouped kernels (the shaders' block width).
const PX: usize = 4;

/// Output rows, pixels and 4-channel blocks per invocation of conv2d_k3.wgsl
/// (scripts/gen_conv2d_k3.py --rows K3_ROWS --px K3_PX generates it).
const K3_ROWS: usize = 4;
const K3_PX: usize = 16;
const K3_CB: usize = 1;

/// vec4 weight slots in conv2d_row8.wgsl's uniform block (64 KiB minus the 64-byte header).
const ROW8_WEIGHTS: usize = 4092;

/// Header of conv2d_row8.wgsl's uniform block; its weights follow.
#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Row8Params {
    n: u32,
    cin: u32,
    h: u32,
    w: u32,
    cout: u32,
    oh: u32,
    ow: u32,
    pt: u32,
    blocks: u32,
    chunks: u32,
    total: u32,
    owb: u32,
    cb0: u32,
    alpha: f32,
    beta: f32,
    _pad: u32,
}

impl Conv2d {
    fn n_inputs(&self) -> usize {
        2 + self.bias as usize + self.epilogue.residual.is_some() as usize
    }

    /// True when the row8 kernel applies: dense, stride 1, dilation 1, input rows of whole
    /// vec4s, and a left pad / kernel width its 16-column row window covers.
    fn row8_fits(&self, x: &[usize], w: &[usize]) -> bool {
        let pl = self.pads[1];
        self.groups == 1
            && self.stride == [1, 1]
            && self.dilation == [1, 1]
            && x.len() == 4
            && w.len() == 4
            && x[3] % 4 == 0
            && pl <= 4
            && w[3] <= pl + 5
            && w[1] * w[2] * w[3] <= ROW8_WEIGHTS
    }

    /// True when the hand-unrolled 3x3 kernel applies (3x3 "same"-style convs on vec4 rows).
    fn k3_fits(&self, x: &[usize], w: &[usize]) -> bool {
        self.row8_fits(x, w)
            && w[2] == 3
            && w[3] == 3
            && self.pads[1] == 1
            // vec4 stores: whole vec4s per output row (OW = W + pl + pr - 2)
            && (x[3] + self.pads[1] + self.pads[3]) % 4 == 2
            && w[1] * 9 * K3_CB <= ROW8_WEIGHTS
    }

    /// The kernel `prepare` uses for these shapes (a forced kernel that does not apply falls
    /// back to the automatic choice).
    pub fn kernel_for(&self, x: &[usize], w: &[usize]) -> ConvKernel {
        let auto = if self.groups > 1 {
            ConvKernel::Grouped
        } else if self.k3_fits(x, w) {
            ConvKernel::K3
        } else if self.row8_fits(x, w) {
            ConvKernel::Row8
        } else {
            ConvKernel::Tiled
        };
        match self.kernel {
            Some(ConvKernel::Direct) => ConvKernel::Direct,
            Some(ConvKernel::Tiled) if self.groups == 1 => ConvKernel::Tiled,
            Some(ConvKernel::Row8) if self.row8_fits(x, w) => ConvKernel::Row8,
            Some(ConvKernel::K3) if self.k3_fits(x, w) => ConvKernel::K3,
            _ => auto,
        }
    }

    /// Validates attributes and shapes; returns the output shape [N, Cout, OH, OW].
    pub fn output_shape(&self, x: &[usize], w: &[usize]) -> Result<[usize; 4]> {
        let op = "Conv";
        let [n, cin, h, wd] = dims4(x, op, "x")?;
        let [cout, cin_g, kh, kw] = dims4(w, op, "w")?;
        non_empty(op, "x", x)?;
        non_empty(op, "w", w)?;
        if self.groups == 0 || self.stride.contains(&0) || self.dilation.contains(&0) {
            return Err(Error::invalid(
                op,
                format!("groups, strides and dilations must be >= 1, got {self:?}"),
            ));
        }
        let g = self.groups;
        if cin % g != 0 || cout % g != 0 {
            return Err(Error::shape(
                op,
                "w",
                format!("Cin ({cin}) and Cout ({cout}) divisible by groups ({g})"),
                format!("{w:?}"),
            ));
        }
        if cin_g != cin / g {
            return Err(Error::shape(
                op,
                "w",
                format!("[Cout, Cin/groups = {}, KH, KW]", cin / g),
                format!("{w:?}"),
            ));
        }
        let [pt, pl, pb, pr] = self.pads;
        let (ph, pw) = (h + pt + pb, wd + pl + pr);
        let (ekh, ekw) = (
            (kh - 1) * self.dilation[0] + 1,
            (kw - 1) * self.dilation[1] + 1,
        );
        if ekh > ph || ekw > pw {
            return Err(Error::shape(
                op,
                "w",
                format!("a (dilated) kernel no larger than the padded input {ph}x{pw}"),
                format!("{w:?} (dilated {ekh}x{ekw})"),
            ));
        }
        Ok([
            n,
            cout,
            (ph - ekh) / self.stride[0] + 1,
            (pw - ekw) / self.stride[1] + 1,
        ])
    }

    fn params(
        &self,
        x: [usize; 4],
        w: [usize; 4],
        out: [usize; 4],
        alpha: f32,
        beta: f32,
    ) -> ConvParams {
        let u = |v: usize| v as u32;
        ConvParams {
            n: u(x[0]),
            cin: u(x[1]),
            h: u(x[2]),
            w: u(x[3]),
            cout: u(out[1]),
            oh: u(out[2]),
            ow: u(out[3]),
            groups: u(self.groups),
            kh: u(w[2]),
            kw: u(w[3]),
            sh: u(self.stride[0]),
            sw: u(self.stride[1]),
            dh: u(self.dilation[0]),
            dw: u(self.dilation[1]),
            pt: u(self.pads[0]),
            pl: u(self.pads[1]),
            cin_g: u(w[1]),
            cout_g: u(out[1] / self.groups),
            alpha,
            beta,
            ..Default::default()
        }
    }
}

/// Workgroup size of the conv kernels per adapter (tuned on lavapipe; see docs/performance.md).
fn workgroup(ctx: &Context) -> u32 {
    if ctx.is_cpu() {
        64
    } else {
        64
    }
}

/// The pipeline for one conv shader with its specialization constants.
fn conv_pipeline(
    ctx: &Context,
    kernel: ConvKernel,
    act: u32,
    res: u32,
    wg: u32,
    kh: usize,
    kw: usize,
    pl: usize,
) -> Result<Arc<Pipeline>> {
    let base = [("ACT", act as f64), ("RES", res as f64), ("WG", wg as f64)];
    match kernel {
        ConvKernel::K3 => ctx.pipeline(&shader!("conv2d_k3"), "main", &base),
        ConvKernel::Row8 => ctx.pipeline(
            &shader!("conv2d_row8"),
            "main",
            &[
                base[0],
                base[1],
                base[2],
                ("KH", kh as f64),
                ("KW", kw as f64),
                ("PL", pl as f64),
            ],
        ),
        ConvKernel::Direct => ctx.pipeline(&shader!("conv2d_direct"), "main", &base),
        ConvKernel::Tiled => ctx.pipeline(
            &shader!("conv2d_tiled"),
            "main",
            &[
                base[0],
                base[1],
                base[2],
                ("KH", kh as f64),
                ("KW", kw as f64),
            ],
        ),
        ConvKernel::Grouped => ctx.pipeline(
            &shader!("conv2d_grouped"),
            "main",
            &[
                base[0],
                base[1],
                base[2],
                ("KH", kh as f64),
                ("KW", kw as f64),
            ],
        ),
    }
}

impl Op for Conv2d {
    fn name(&self) -> &str {
        "Conv"
    }

    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let n = self.n_inputs();
        expect_inputs("Conv", inputs.len(), n, n)?;
        let out = self.output_shape(inputs[0], inputs[1])?;
        if self.bias && inputs[2] != [out[1]] {
            return Err(Error::shape(
                "Conv",
                "bias",
                format!("[{}]", out[1]),
                format!("{:?}", inputs[2]),
            ));
        }
        if self.epilogue.residual.is_some() && inputs[n - 1] != out {
            return Err(Error::shape(
                "Conv",
                "residual",
                format!("{out:?} (the output shape)"),
                format!("{:?}", inputs[n - 1]),
            ));
        }
        Ok(vec![out.to_vec()])
    }

    fn prepare(
        &self,
        ctx: &Context,
        inputs: &[&GpuTensor],
        outputs: &[&GpuTensor],
    ) -> Result<Prepared> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape.as_slice()).collect();
        let out = self.output_shapes(&shapes)?;
        check_output("Conv", outputs, &out[0])?;
        let (x, w, y) = (inputs[0], inputs[1], outputs[0]);
        let xs = dims4(&x.shape, "Conv", "x")?;
        let ws = dims4(&w.shape, "Conv", "w")?;
        let os = dims4(&y.shape, "Conv", "y")?;
        let (act, res, alpha, beta) = self.epilogue.codes("Conv")?;
        let mut keep = Vec::new();
        let bias = if self.bias {
            inputs[2].clone()
        } else {
            let z = ctx.upload(&Tensor::zeros(&[os[1]]))?;
            keep.push(z.clone());
            z
        };
        // Bound but never read when RES == 0 (x is read-only like the residual binding).
        let resid = if self.epilogue.residual.is_some() {
            inputs[inputs.len() - 1]
        } else {
            x
        };
        let kernel = self.kernel_for(&x.shape, &w.shape);
        let wg = workgroup(ctx);
        if matches!(kernel, ConvKernel::Row8 | ConvKernel::K3) {
            let pipe = conv_pipeline(ctx, kernel, act, res, wg, ws[2], ws[3], self.pads[1])?;
            let (rows, px, cbg) = if kernel == ConvKernel::K3 {
                (K3_ROWS, K3_PX, K3_CB)
            } else {
                (1, 8, 1)
            };
            let dispatches = row8_dispatches(
                ctx,
                &pipe,
                [x, &bias, resid, y],
                w,
                xs,
                os,
                self.pads[0],
                alpha,
                beta,
                wg,
                rows,
                px,
                cbg,
            )?;
            return Ok(Prepared { dispatches, keep });
        }
        let mut p = self.params(xs, ws, os, alpha, beta);
        let pipe = conv_pipeline(ctx, kernel, act, res, wg, ws[2], ws[3], self.pads[1])?;
        let groups = match kernel {
            ConvKernel::Direct => {
                p.total = (os[0] * os[1] * os[2] * os[3]) as u32;
                p.total.div_ceil(wg)
            }
            ConvKernel::Tiled | ConvKernel::Grouped | ConvKernel::Row8 | ConvKernel::K3 => {
                p.owb = os[3].div_ceil(PX) as u32;
                p.chunks = (os[2] as u32 * p.owb).div_ceil(wg);
                p.blocks = if kernel == ConvKernel::Grouped {
                    os[1] as u32
                } else {
                    os[1].div_ceil(4) as u32
                };
                p.total = os[0] as u32 * p.blocks * p.chunks;
                p.total
            }
        };
        let wbuf = if kernel == ConvKernel::Tiled {
            let packed = pack_weights(ctx, w, ws)?;
            keep.push(packed.clone());
            packed
        } else {
            w.clone()
        };
        let d = ctx.dispatch(
            format!("Conv {kernel:?} {}x{}", ws[2], ws[3]),
            &pipe,
            &[x, &wbuf, &bias, resid, y],
            &params_bytes(&p),
            grid(groups),
        )?;
        Ok(Prepared {
            dispatches: vec![d],
            keep,
        })
    }

    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape.as_slice()).collect();
        let out = self.output_shapes(&shapes)?;
        let (x, w) = (inputs[0], inputs[1]);
        let [n, cin, h, wd] = dims4(&x.shape, "Conv", "x")?;
        let [_, cin_g, kh, kw] = dims4(&w.shape, "Conv", "w")?;
        let [_, cout, oh, ow] = dims4(&out[0], "Conv", "y")?;
        let cout_g = cout / self.groups;
        let bias = self.bias.then(|| inputs[2]);
        let resid = self.epilogue.residual.map(|_| inputs[inputs.len() - 1]);
        let mut y = Tensor::zeros(&out[0]);
        let [sh, sw] = self.stride;
        let [dh, dw] = self.dilation;
        let (pt, pl) = (self.pads[0] as isize, self.pads[1] as isize);
        for b in 0..n {
            for co in 0..cout {
                let ci0 = (co / cout_g) * cin_g;
                for oy in 0..oh {
                    for ox in 0..ow {
                        let mut acc = 0f64;
                        for ci in 0..cin_g {
                            for ky in 0..kh {
                                let iy = (oy * sh + ky * dh) as isize - pt;
                                if iy < 0 || iy >= h as isize {
                                    continue;
                                }
                                for kx in 0..kw {
                                    let ix = (ox * sw + kx * dw) as isize - pl;
                                    if ix < 0 || ix >= wd as isize {
                                        continue;
                                    }
                                    let xv = x.data[((b * cin + ci0 + ci) * h + iy as usize) * wd
                                        + ix as usize];
                                    let wv = w.data[((co * cin_g + ci) * kh + ky) * kw + kx];
                                    acc += xv as f64 * wv as f64;
                                }
                            }
                        }
                        let i = ((b * cout + co) * oh + oy) * ow + ox;
                        let v = acc as f32 + bias.map_or(0.0, |t| t.data[co]);
                        y.data[i] = self.epilogue.apply(v, resid.map_or(0.0, |t| t.data[i]));
                    }
                }
            }
        }
        Ok(vec![y])
    }
}

/// Packs [Cout, Cin, KH, KW] weights into [ceil(Cout/4)][Cin][KH][KW][4] on the GPU, now.
fn pack_weights(ctx: &Context, w: &GpuTensor, ws: [usize; 4]) -> Result<GpuTensor> {
    let [cout, cin, kh, kw] = ws;
    let cb = cout.div_ceil(4);
    let packed = ctx.empty(&[cb * cin * kh * kw * 4], DType::F32)?;
    let total = (cb * cin * kh * kw * 4) as u32;
    let pp = PackParams {
        cout: cout as u32,
        cin: cin as u32,
        khw: (kh * kw) as u32,
        total,
    };
    let pipe = ctx.pipeline(&shader!("conv2d_pack"), "main", &[])?;
    let d = ctx.dispatch(
        "Conv pack weights",
        &pipe,
        &[w, &packed],
        &params_bytes(&pp),
        grid(total.div_ceil(64)),
    )?;
    ctx.run(&[d])?;
    Ok(packed)
}

/// The row8 kernel's dispatches: output channels split into groups of 4-channel blocks whose
/// weights fit one 64 KiB uniform block each. Weights are read back and packed on the CPU, once.
#[allow(clippy::too_many_arguments)]
fn row8_dispatches(
    ctx: &Context,
    pipe: &Arc<Pipeline>,
    [x, bias, resid, y]: [&GpuTensor; 4],
    w: &GpuTensor,
    xs: [usize; 4],
    os: [usize; 4],
    pt: usize,
    alpha: f32,
    beta: f32,
    wg: u32,
    rows: usize,
    px: usize,
    cbg: usize,
) -> Result<Vec<crate::gpu::Dispatch>> {
    let wt = ctx.download(w)?;
    let [cout, cin, kh, kw] = dims4(&w.shape, "Conv", "w")?;
    let per_block = cin * kh * kw;
    let cbs = cout.div_ceil(4);
    // Whole groups of `cbg` blocks per dispatch (k3_fits guarantees at least one fits).
    let blocks_per = ((ROW8_WEIGHTS / per_block) / cbg).max(1) * cbg;
    let owb = os[3].div_ceil(px) as u32;
    let chunks = (os[2].div_ceil(rows) as u32 * owb).div_ceil(wg);
    let mut out = Vec::new();
    let mut cb0 = 0;
    while cb0 < cbs {
        let blocks = blocks_per.min(cbs - cb0);
        let groups = blocks.div_ceil(cbg);
        let header = Row8Params {
            n: xs[0] as u32,
            cin: cin as u32,
            h: xs[2] as u32,
            w: xs[3] as u32,
            cout: cout as u32,
            oh: os[2] as u32,
            ow: os[3] as u32,
            pt: pt as u32,
            blocks: groups as u32,
            chunks,
            total: xs[0] as u32 * groups as u32 * chunks,
            owb,
            cb0: cb0 as u32,
            alpha,
            beta,
            _pad: 0,
        };
        // wt[((cbl * cin + ci) * kh + ky) * kw + kx][lane] = w[4 (cb0 + cbl) + lane, ci, ky, kx]
        let mut packed = vec![0f32; ROW8_WEIGHTS * 4];
        for cbl in 0..blocks {
            for lane in 0..4 {
                let co = (cb0 + cbl) * 4 + lane;
                if co >= cout {
                    continue;
                }
                for k in 0..per_block {
                    packed[(cbl * per_block + k) * 4 + lane] = wt.data[co * per_block + k];
                }
            }
        }
        let mut bytes = params_bytes(&header);
        bytes.extend_from_slice(bytemuck::cast_slice(&packed));
        let label = format!(
            "Conv {kh}x{kw} co {}..{}",
            cb0 * 4,
            ((cb0 + blocks) * 4).min(cout)
        );
        out.push(ctx.dispatch(
            label,
            pipe,
            &[x, bias, resid, y],
            &bytes,
            grid(header.total),
        )?);
        cb0 += blocks;
    }
    Ok(out)
}
