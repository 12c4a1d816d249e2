//! Dense 2-D convs as one product (`ConvKernel::Im2col`), on the MatMul op's kernels, in one of
//! two layouts (`Layout`):
//! - **W P** (one image, OH OW % 4 == 0, Cout >= 32): Y[Cout, OH OW] = W[Cout, Kp] P[Kp, OH OW]
//!   with P the patches transposed (`im2col.wgsl` `main_t`), or x itself for a pointwise conv
//!   (1x1, stride 1, unpadded, Cin % 4 == 0: no copy at all); the bias is one per row of the
//!   product (matmul_sg's bias column) and the conv epilogue is the product's, so Y is the
//!   conv's output as it stands.
//! - **rows** (batches, odd maps, few output channels): the patch matrix cols[(n, oy, ox), (ci,
//!   ky, kx)] (`main`), times the weights laid out once as B[(ci, ky, kx), co] (a constant: the
//!   uniform-B or subgroup kernels), then the product's rows to NCHW with the epilogue
//!   (`conv_rows_out.wgsl`).
//!
//! Patch rows are padded with zeros to whole vec4s (the products' vec4 K).
//!
//! Why (lavapipe, docs/performance.md "Session 10"): the direct kernels keep their weights in
//! 64 KiB uniform blocks, one dispatch per block, so a deep layer (256 -> 256 or 512 -> 512
//! channels on a 14x14 or 7x7 map) runs 50 - 160 dispatches of a few workgroups each; and a
//! dense conv no generated kernel covers (the 7x7 stride-2 stem of a ResNet, convnext's 2x2
//! downsampling, 1x1 convs on 7x7 maps, dilated convs) falls to the tiled kernel at 1 - 4
//! GFLOP/s. The MatMul kernels do either in one product at 15 - 35 GFLOP/s.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::conv::{Conv2d, ConvKernel, Epilogue, UNIFORM_WEIGHTS, WIDEN_MIN_FLOP};
use crate::ops::matmul::MatMul;
use crate::ops::{dispatch_grid, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{dims4, DType, GpuTensor, Tensor};

crate::wgsl_struct! {
    pub(crate) struct Im2colParams {
        n: u32, kp4: u32, k: u32, taps: u32,
        kh: u32, kw: u32, ohw: u32, ow: u32,
        cin: u32, h: u32, w: u32, m4: u32,
        /// stride (y, x), dilation (y, x)
        sd: [u32; 4],
        /// pads top, left (then unused)
        pad: [u32; 4],
    }
}

crate::wgsl_struct! {
    pub(crate) struct ConvRowsParams {
        n: u32, m: u32, cout: u32, cb: u32,
        alpha: f32, beta: f32, _p: [u32; 2],
    }
}

/// Patch matrices above this size stay on the direct kernels in the automatic choice (each
/// im2col conv holds its own matrix and product).
const MAX_AUTO_BYTES: usize = 32 << 20;

/// Fewest output pixels (N OH OW) for the rows layout, and fewest output channels for the W P
/// one: the subgroup MatMul kernels' smallest row count.
const MIN_ROWS: usize = 32;

/// Output pixels per weight block under which a uniform-weight kernel's dispatches are too
/// small to pay for themselves (a 14x14 map: 196; the shipped network's 8x16 maps of 4
/// cameras: 512).
const FEW_PIXELS: usize = 256;

/// Per conv: the patch matrix's width (Cin KH KW rounded up to 4), its rows and the output's
/// channels and pixels per image.
struct Sizes {
    k: usize,
    kp: usize,
    rows: usize,
    cout: usize,
    m: usize,
    ow: usize,
}

/// The product's layout (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    /// W P; `pointwise`: P is x itself.
    Wp {
        pointwise: bool,
    },
    Rows,
}

impl Conv2d {
    fn im2col_sizes(&self, x: &[usize], w: &[usize]) -> Option<Sizes> {
        if self.groups != 1 || x.len() != 4 || w.len() != 4 {
            return None;
        }
        let out = self.output_shape(x, w).ok()?;
        let k = w[1] * w[2] * w[3];
        let m = out[2] * out[3];
        Some(Sizes {
            k,
            kp: k.next_multiple_of(4),
            rows: out[0] * m,
            cout: w[0],
            m,
            ow: out[3],
        })
    }

    fn layout(&self, x: &[usize], s: &Sizes) -> Layout {
        if x[0] == 1 && s.m % 4 == 0 && s.cout >= MIN_ROWS {
            let pointwise =
                s.k == x[1] && self.stride == [1, 1] && self.pads == [0; 4] && x[1] % 4 == 0;
            Layout::Wp { pointwise }
        } else {
            Layout::Rows
        }
    }

    /// Bytes of the patch matrix (none for a pointwise W P product).
    fn patch_bytes(&self, x: &[usize], s: &Sizes) -> usize {
        match self.layout(x, s) {
            Layout::Wp { pointwise: true } => 0,
            _ => 4 * s.rows * s.kp,
        }
    }

    /// True when the im2col product can run this conv: dense, and its patch matrix and product
    /// fit a storage binding.
    pub(crate) fn im2col_fits(&self, ctx: &Context, x: &[usize], w: &[usize]) -> bool {
        let limit = ctx.limits.max_storage_buffer_binding_size;
        self.im2col_sizes(x, w).is_some_and(|s| {
            let bytes = 4 * s.rows * s.kp.max(s.cout);
            (bytes as u64) <= limit
        })
    }

    /// True where the product is worth a choice (the automatic one or an autotune candidate):
    /// adapters with 8-lane subgroups (where it was measured), enough rows for the subgroup
    /// MatMul kernels, or few enough for matmul_gemv (a conv on a 1x1 map: a squeeze-excite
    /// block's, a classifier head's), and a patch matrix of moderate size.
    pub(crate) fn im2col_plausible(&self, ctx: &Context, x: &[usize], w: &[usize]) -> bool {
        // `BEVRT_IM2COL=0` turns the product off (A/B measurements).
        if std::env::var("BEVRT_IM2COL").is_ok_and(|v| v == "0") {
            return false;
        }
        self.im2col_sizes(x, w).is_some_and(|s| {
            ctx.has_subgroups_of_8()
                && (s.rows >= MIN_ROWS || crate::ops::matmul::gemv_fits(s.rows))
                && self.patch_bytes(x, &s) <= MAX_AUTO_BYTES
                && self.im2col_fits(ctx, x, w)
        })
    }

    /// The automatic choice (`kernel_on`), where `im2col_plausible`: a dense conv that would
    /// otherwise take the tiled kernel, a uniform-weight kernel (widened or not) whose weights
    /// need several blocks over few output pixels, or a pointwise conv of one image whose
    /// product runs on matmul_sg4 (OH OW % 16 == 0; 1.0 - 1.6x the 1x1 kernel, session 10).
    pub(crate) fn im2col_pays(
        &self,
        ctx: &Context,
        x: &[usize],
        w: &[usize],
        direct: ConvKernel,
    ) -> bool {
        let Some(s) = self.im2col_sizes(x, w) else {
            return false;
        };
        if !self.im2col_plausible(ctx, x, w) {
            return false;
        }
        let blocks = (s.cout.div_ceil(4) * s.k).div_ceil(UNIFORM_WEIGHTS);
        let deep = blocks > 4 && s.rows < FEW_PIXELS;
        // Below this the tiled kernel's one dispatch costs less than the product's three.
        let big = 2 * s.rows * s.cout * s.k >= WIDEN_MIN_FLOP;
        let pointwise_sg4 = self.layout(x, &s) == Layout::Wp { pointwise: true } && s.m % 16 == 0;
        match direct {
            // A narrow map runs widened on the uniform-weight kernels (`Conv2d::widened`).
            ConvKernel::Tiled => deep || (big && self.widened(ctx, x, w).is_none()),
            ConvKernel::K1sg => deep || pointwise_sg4,
            ConvKernel::K3sg | ConvKernel::K3s2sg | ConvKernel::Row8 => deep,
            _ => false,
        }
    }

    /// The product's dispatches (the conv's weights read back once and laid out).
    pub(crate) fn prepare_im2col(
        &self,
        ctx: &Context,
        inputs: &Tensors,
        outputs: &Tensors,
    ) -> Result<Prepared> {
        let (x, w) = (inputs[0], inputs[1]);
        let s = self
            .im2col_sizes(&x.shape, &w.shape)
            .ok_or_else(|| Error::invalid("Conv", "im2col takes dense 2-D convs only"))?;
        match self.layout(&x.shape, &s) {
            Layout::Wp { pointwise } => self.prepare_wp(ctx, inputs, outputs, &s, pointwise),
            Layout::Rows => self.prepare_rows(ctx, inputs, outputs, &s),
        }
    }

    /// The patch dispatch: `entry` `main` (rows, [N M, Kp]) or `main_t` (transposed, [Kp, M]).
    fn patches(
        &self,
        ctx: &Context,
        x: &GpuTensor,
        ws: [usize; 4],
        s: &Sizes,
        (entry, out): (&str, &GpuTensor),
    ) -> Result<crate::gpu::Dispatch> {
        let xs = dims4(&x.shape, "Conv", "x")?;
        let u = |v: usize| v as u32;
        let n4 = u(s.rows * s.kp / 4);
        let p = Im2colParams {
            n: n4,
            kp4: u(s.kp / 4),
            k: u(s.k),
            taps: u(ws[2] * ws[3]),
            kh: u(ws[2]),
            kw: u(ws[3]),
            ohw: u(s.m),
            ow: u(s.ow),
            cin: u(xs[1]),
            h: u(xs[2]),
            w: u(xs[3]),
            m4: u(s.m / 4),
            sd: [
                self.stride[0],
                self.stride[1],
                self.dilation[0],
                self.dilation[1],
            ]
            .map(u),
            pad: [u(self.pads[0]), u(self.pads[1]), 0, 0],
        };
        let pipe = ctx.pipeline(&shader!("im2col"), entry, &[])?;
        let label = format!("Conv Im2col {}x{} patches {:?}", ws[2], ws[3], out.shape);
        dispatch_grid(ctx, label, &pipe, &[x, out], &p, n4.div_ceil(256))
    }

    /// W P: the weights as A [Cout, Kp], the patches transposed (or x) as B, the bias as a
    /// column, the epilogue in the product, Y and a residual seen as [Cout, M].
    fn prepare_wp(
        &self,
        ctx: &Context,
        inputs: &Tensors,
        outputs: &Tensors,
        s: &Sizes,
        pointwise: bool,
    ) -> Result<Prepared> {
        let (x, w, y) = (inputs[0], inputs[1], outputs[0]);
        let ws = dims4(&w.shape, "Conv", "w")?;
        let wt = ctx.download(w)?;
        let mut a = vec![0f32; s.cout * s.kp];
        for co in 0..s.cout {
            a[co * s.kp..co * s.kp + s.k].copy_from_slice(&wt.data[co * s.k..(co + 1) * s.k]);
        }
        let a = ctx.upload(&Tensor::new(vec![s.cout, s.kp], a)?)?;
        let mut keep = vec![a.clone()];
        let mut dispatches = Vec::new();
        let b = if pointwise {
            x.reshaped(vec![s.k, s.m])?
        } else {
            let cols = ctx.empty(&[s.kp, s.m], DType::F32)?;
            dispatches.push(self.patches(ctx, x, ws, s, ("main_t", &cols))?);
            keep.push(cols.clone());
            cols
        };
        let mut ins = vec![a, b];
        if self.bias {
            ins.push(inputs[2].reshaped(vec![s.cout, 1])?);
        }
        if self.epilogue.residual.is_some() {
            ins.push(inputs[inputs.len() - 1].reshaped(vec![s.cout, s.m])?);
        }
        let product = MatMul {
            bias: self.bias,
            epilogue: self.epilogue,
            const_b: false,
            kernel: None,
        };
        let refs: Vec<&GpuTensor> = ins.iter().collect();
        let out = y.reshaped(vec![s.cout, s.m])?;
        let mm = product.prepare(ctx, &refs, &[&out])?;
        dispatches.extend(mm.dispatches);
        keep.extend(mm.keep);
        Ok(Prepared { dispatches, keep })
    }

    /// Rows: patches [N M, Kp] x the weights as B [Kp, Cout] (+ bias row), then the rows to
    /// NCHW with the epilogue.
    fn prepare_rows(
        &self,
        ctx: &Context,
        inputs: &Tensors,
        outputs: &Tensors,
        s: &Sizes,
    ) -> Result<Prepared> {
        let (x, w, y) = (inputs[0], inputs[1], outputs[0]);
        let ws = dims4(&w.shape, "Conv", "w")?;
        let cols = ctx.empty(&[s.rows, s.kp], DType::F32)?;
        let prod = ctx.empty(&[s.rows, s.cout], DType::F32)?;
        let wt = ctx.download(w)?;
        let mut b = vec![0f32; s.kp * s.cout];
        for co in 0..s.cout {
            for (k, v) in wt.data[co * s.k..(co + 1) * s.k].iter().enumerate() {
                b[k * s.cout + co] = *v;
            }
        }
        let b = ctx.upload(&Tensor::new(vec![s.kp, s.cout], b)?)?;
        let mut dispatches = vec![self.patches(ctx, x, ws, s, ("main", &cols))?];
        let product = MatMul {
            bias: self.bias,
            epilogue: Epilogue::none(),
            const_b: true,
            kernel: None,
        };
        let mut ins = vec![&cols, &b];
        if self.bias {
            ins.push(inputs[2]);
        }
        let mut keep = vec![cols.clone(), prod.clone(), b.clone()];
        let mm = product.prepare(ctx, &ins, &[&prod])?;
        dispatches.extend(mm.dispatches);
        keep.extend(mm.keep);
        let (act, res, alpha, beta) = self.epilogue.codes("Conv")?;
        // Bound but not read without a residual.
        let resid = if self.epilogue.residual.is_some() {
            inputs[inputs.len() - 1]
        } else {
            &prod
        };
        let u = |v: usize| v as u32;
        let total = u(s.rows * s.cout.div_ceil(4));
        let p = ConvRowsParams {
            n: total,
            m: u(s.m),
            cout: u(s.cout),
            cb: u(s.cout.div_ceil(4)),
            alpha,
            beta,
            ..Default::default()
        };
        let consts = [("ACT", act as f64), ("RES", res as f64)];
        let pipe = ctx.pipeline(&shader!("conv_rows_out"), "main", &consts)?;
        dispatches.push(dispatch_grid(
            ctx,
            format!("Conv Im2col out {}x{}", s.cout, s.m),
            &pipe,
            &[&prod, resid, y],
            &p,
            total.div_ceil(256),
        )?);
        Ok(Prepared { dispatches, keep })
    }
}
