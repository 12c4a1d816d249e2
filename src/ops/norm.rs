//! Normalisation: ONNX LayerNormalization (normalise over the trailing dims from `axis`), the
//! channel-wise LayerNorm of NCHW maps used by the transformer blocks (normalise over C for
//! every pixel), and inference BatchNormalization as a per-channel affine (the unfused fallback;
//! most BatchNorms are folded into the preceding Conv at import).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::divide::{AxisMap, Division};
use crate::ops::softmax::normalize_axis;
use crate::ops::{
    dispatch_grid, expect_inputs, fits_u32, non_empty, shapes, Op, Prepared, Tensors,
};
use crate::shader;
use crate::tensor::{dims4, numel, shape_str, GpuTensor, Tensor};

const LN_WG: u32 = 64;
const BN_WG: u32 = 256;

/// ONNX LayerNormalization. Inputs: `x`, `scale`, optional `bias`; `scale` and `bias` hold one
/// value per normalised element (shape = the trailing dims of `x` from `axis`, leading 1s
/// allowed). Only the first output (Y) is produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerNorm {
    /// ONNX `axis` (default -1).
    pub axis: i64,
    /// ONNX `epsilon` (default 1e-5).
    pub epsilon: f32,
}

/// LayerNorm over the channels of an NCHW map, separately for every pixel (n, h, w): what a
/// transformer block's `LayerNorm(C)` on tokens computes when the tokens stay in NCHW layout.
/// Inputs: `x` [N, C, H, W], `scale` [C], optional `bias` [C].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelLayerNorm {
    pub epsilon: f32,
}

/// Inference BatchNormalization (ONNX, `training_mode = 0`). Inputs: `x` [N, C, ...], `scale`,
/// `bias`, `mean`, `var`, each [C].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchNorm {
    pub epsilon: f32,
}

crate::wgsl_struct! {
    pub(crate) struct NormParams {
        rows: u32,
        len: u32,
        inner: u32,
        eps: f32,
    }
}

/// `shape` with its leading 1s removed.
fn strip_ones(shape: &[usize]) -> &[usize] {
    let lead = shape.iter().take_while(|&&d| d == 1).count();
    &shape[lead.min(shape.len().saturating_sub(1))..]
}

/// Checks that parameter `name` of `op` has `shape` equal to `want` (leading 1s ignored).
fn check_param(op: &str, name: &str, shape: &[usize], want: &[usize]) -> Result<()> {
    if strip_ones(shape) != strip_ones(want) {
        return Err(Error::shape(op, name, shape_str(want), shape_str(shape)));
    }
    Ok(())
}

/// layernorm_v4.wgsl's workgroup size (small workgroups spread better over lavapipe's threads).
const LN4_WG: u32 = 16;

/// The layer norm kernel over [outer, len, inner] rows (shared by both LayerNorm ops).
fn layernorm_dispatch(
    ctx: &Context,
    label: &str,
    inputs: &[&GpuTensor],
    out: &GpuTensor,
    layout: (usize, usize, usize),
    eps: f32,
) -> Result<Prepared> {
    let (outer, len, inner) = layout;
    let rows = (outer * inner) as u32;
    let has_bias = inputs.len() > 2;
    let bias = if has_bias { inputs[2] } else { inputs[1] };
    // Contiguous rows of whole vec4s: the vec4 kernel (a quarter of the loads).
    let v4 = inner == 1 && len % 4 == 0;
    crate::ops::check_row_steps(ctx, label, len, if v4 { len / 4 } else { len })?;
    let (p, wg) = if v4 {
        let consts = [("HAS_BIAS", has_bias as u32 as f64), ("WG", LN4_WG as f64)];
        // Subgroups of 8 share the scale and bias loads (`main_sg`).
        let entry = if ctx.has_subgroups_of_8() {
            "main_sg"
        } else {
            "main"
        };
        (
            ctx.pipeline(&shader!("layernorm_v4"), entry, &consts)?,
            LN4_WG,
        )
    } else {
        let consts = [("HAS_BIAS", has_bias as u32 as f64)];
        (ctx.pipeline(&shader!("layernorm"), "main", &consts)?, LN_WG)
    };
    let params = NormParams {
        rows,
        len: len as u32,
        inner: inner as u32,
        eps,
    };
    dispatch_grid(
        ctx,
        label,
        &p,
        &[inputs[0], inputs[1], bias, out],
        &params,
        rows.div_ceil(wg),
    )
    .map(Prepared::one)
}

fn layernorm_cpu(
    x: &Tensor,
    scale: &[f32],
    bias: Option<&[f32]>,
    layout: (usize, usize, usize),
    eps: f32,
) -> Tensor {
    let (outer, len, inner) = layout;
    let mut y = vec![0f32; x.numel()];
    for o in 0..outer {
        for i in 0..inner {
            let idx = |k: usize| (o * len + k) * inner + i;
            let mean = (0..len).map(|k| x.data[idx(k)] as f64).sum::<f64>() / len as f64;
            let var = (0..len)
                .map(|k| (x.data[idx(k)] as f64 - mean).powi(2))
                .sum::<f64>()
                / len as f64;
            let inv = 1.0 / (var + eps as f64).sqrt();
            for k in 0..len {
                let b = bias.map_or(0.0, |b| b[k] as f64);
                y[idx(k)] = ((x.data[idx(k)] as f64 - mean) * inv * scale[k] as f64 + b) as f32;
            }
        }
    }
    Tensor {
        shape: x.shape.clone(),
        data: y,
    }
}

impl LayerNorm {
    fn layout(&self, shape: &[usize]) -> Result<(usize, usize, usize)> {
        let a = normalize_axis("LayerNormalization", self.axis, shape.len())?;
        Ok((numel(&shape[..a]), numel(&shape[a..]), 1))
    }
}

impl Op for LayerNorm {
    crate::op_name!("LayerNormalization");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let op = "LayerNormalization";
        expect_inputs(op, inputs.len(), 2, 3)?;
        non_empty(op, "x", inputs[0])?;
        fits_u32(op, "x", inputs[0])?;
        let a = normalize_axis(op, self.axis, inputs[0].len())?;
        let normalized = &inputs[0][a..];
        check_param(op, "scale", inputs[1], normalized)?;
        if inputs.len() > 2 {
            check_param(op, "bias", inputs[2], normalized)?;
        }
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&shapes(inputs))?;
        layernorm_dispatch(
            ctx,
            "LayerNormalization",
            inputs,
            outputs[0],
            self.layout(&inputs[0].shape)?,
            self.epsilon,
        )
    }
    fn divide(&self, inputs: &[&[usize]]) -> Option<Division> {
        let a = normalize_axis("LayerNormalization", self.axis, inputs.first()?.len()).ok()?;
        Division::leading(inputs, a)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        self.output_shapes(&shapes(inputs))?;
        let bias = inputs.get(2).map(|b| b.data.as_slice());
        Ok(vec![layernorm_cpu(
            inputs[0],
            &inputs[1].data,
            bias,
            self.layout(&inputs[0].shape)?,
            self.epsilon,
        )])
    }
}

impl Op for ChannelLayerNorm {
    crate::op_name!("ChannelLayerNorm");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let op = "ChannelLayerNorm";
        expect_inputs(op, inputs.len(), 2, 3)?;
        let [_, c, _, _] = dims4(inputs[0], op, "x")?;
        non_empty(op, "x", inputs[0])?;
        fits_u32(op, "x", inputs[0])?;
        check_param(op, "scale", inputs[1], &[c])?;
        if inputs.len() > 2 {
            check_param(op, "bias", inputs[2], &[c])?;
        }
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&shapes(inputs))?;
        let [n, c, h, w] = dims4(&inputs[0].shape, "ChannelLayerNorm", "x")?;
        layernorm_dispatch(
            ctx,
            "ChannelLayerNorm",
            inputs,
            outputs[0],
            (n, c, h * w),
            self.epsilon,
        )
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        self.output_shapes(&shapes(inputs))?;
        let [n, c, h, w] = dims4(&inputs[0].shape, "ChannelLayerNorm", "x")?;
        let bias = inputs.get(2).map(|b| b.data.as_slice());
        Ok(vec![layernorm_cpu(
            inputs[0],
            &inputs[1].data,
            bias,
            (n, c, h * w),
            self.epsilon,
        )])
    }
}

crate::wgsl_struct! {
    pub(crate) struct BnParams {
        total: u32,
        c: u32,
        inner: u32,
        eps: f32,
    }
}

/// The check of a normalisation's input x [N, C, ...]: rank 2 or more, not empty, indexable
/// with u32.
pub(crate) fn nc_input(op: &str, x: &[usize]) -> Result<()> {
    if x.len() < 2 {
        return Err(Error::shape(
            op,
            "x",
            "[N, C, ...] (rank >= 2)",
            shape_str(x),
        ));
    }
    non_empty(op, "x", x)?;
    fits_u32(op, "x", x)
}

const BN_INPUTS: [&str; 5] = ["x", "scale", "bias", "mean", "var"];

impl Op for BatchNorm {
    crate::op_name!("BatchNormalization");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let op = "BatchNormalization";
        expect_inputs(op, inputs.len(), 5, 5)?;
        let x = inputs[0];
        nc_input(op, x)?;
        for (i, name) in BN_INPUTS.iter().enumerate().skip(1) {
            if inputs[i] != [x[1]] {
                return Err(Error::shape(
                    op,
                    *name,
                    format!("[{}]", x[1]),
                    shape_str(inputs[i]),
                ));
            }
        }
        Ok(vec![x.to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&shapes(inputs))?;
        let x = &inputs[0].shape;
        let total = numel(x) as u32;
        let params = BnParams {
            total,
            c: x[1] as u32,
            inner: numel(&x[2..]) as u32,
            eps: self.epsilon,
        };
        let p = ctx.pipeline(&shader!("batchnorm"), "main", &[])?;
        let bufs = [
            inputs[0], inputs[1], inputs[2], inputs[3], inputs[4], outputs[0],
        ];
        dispatch_grid(
            ctx,
            "BatchNormalization",
            &p,
            &bufs,
            &params,
            total.div_ceil(BN_WG),
        )
        .map(Prepared::one)
    }
    /// Batch and channels divide; the per-channel parameters follow the channels.
    fn divide(&self, inputs: &[&[usize]]) -> Option<Division> {
        let mut d = Division::leading(&inputs[..1], 2)?;
        d.inputs
            .extend(inputs[1..].iter().map(|_| vec![AxisMap::Follow(1)]));
        Some(d)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        self.output_shapes(&shapes(inputs))?;
        let x = inputs[0];
        let (c, inner) = (x.shape[1], numel(&x.shape[2..]));
        let [s, b, m, v] = [
            &inputs[1].data,
            &inputs[2].data,
            &inputs[3].data,
            &inputs[4].data,
        ];
        let data = x
            .data
            .iter()
            .enumerate()
            .map(|(i, &val)| {
                let ch = (i / inner) % c;
                (((val - m[ch]) as f64) / ((v[ch] + self.epsilon) as f64).sqrt() * s[ch] as f64
                    + b[ch] as f64) as f32
            })
            .collect();
        Ok(vec![Tensor {
            shape: x.shape.clone(),
            data,
        }])
    }
}

// ---- The graph nodes: ONNX `BatchNormalization` (inference) and `LayerNormalization` ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::reduce::RowStats;
use crate::tensor::DType;

impl BatchNorm {
    pub fn from_onnx(n: &OnnxNode) -> Built<BatchNorm> {
        if n.flag("training_mode") {
            return Err("training_mode=1 (only inference is supported)".into());
        }
        Ok(BatchNorm {
            epsilon: n.attrs.float("epsilon", 1e-5),
        })
    }
}

impl GraphOp for BatchNorm {
    crate::node_kind!("BatchNormalization");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        if x.len() < 2 {
            return Err(cx.err("input must be (N, C, ...)"));
        }
        for i in 1..5 {
            if cx.shape(i)? != [x[1]] {
                return Err(cx.err(format!("input {i} must have shape [{}]", x[1])));
            }
        }
        Ok(vec![(x.to_vec(), DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        for i in 0..5 {
            cx.input(i)?;
        }
        Ok(vec![Kernel::new(*self, 0..5)])
    }
}

impl LayerNorm {
    pub fn from_onnx(n: &OnnxNode) -> Built<LayerNorm> {
        if n.attrs.has("stash_type") && n.attrs.int("stash_type", 1) != 1 {
            n.unsupported(format!(
                "stash_type {} (only 1 = float32)",
                n.attrs.int("stash_type", 1)
            ));
        }
        Ok(LayerNorm {
            axis: n.attrs.int("axis", -1),
            epsilon: n.attrs.float("epsilon", 1e-5),
        })
    }
}

impl GraphOp for LayerNorm {
    crate::node_kind!("LayerNormalization");
    /// Y, and the optional Mean and InvStdDev.
    fn max_outputs(&self) -> usize {
        3
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        let a = cx.axis(self.axis, x.len())?;
        for i in 1..3 {
            if let Some(v) = cx.opt(i) {
                if crate::ops::node::broadcast(v.shape, &x[a..]).as_deref() != Some(&x[a..]) {
                    return Err(cx.err(format!(
                        "input {i} shape {:?} does not broadcast to {:?}",
                        v.shape,
                        &x[a..]
                    )));
                }
            }
        }
        let stats: Vec<usize> = (0..x.len()).map(|i| if i < a { x[i] } else { 1 }).collect();
        let mut out = vec![(x.to_vec(), DType::F32)];
        out.extend(std::iter::repeat_n(
            (stats, DType::F32),
            cx.outputs.len().saturating_sub(1),
        ));
        Ok(out)
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        cx.input(1)?;
        let mut ks = vec![Kernel::over_present(*self, cx)];
        let a = cx.axis(self.axis, cx.shape(0)?.len())?;
        for k in 1..cx.outputs.len() {
            let op = RowStats {
                axis: a,
                inv_std: k == 2,
                epsilon: self.epsilon,
            };
            ks.push(Kernel {
                op: Box::new(op),
                inputs: vec![(0, None)],
                output: (k, None),
            });
        }
        Ok(ks)
    }
}
