//! Lowering: each IR node to the GPU op(s) of `crate::ops` that compute it, with the value ids
//! they read and write. Views (Reshape & co.) lower to nothing; a 1-D Conv runs as a 2-D one
//! through reshaped views. Every node that cannot be lowered is reported, all at once, before
//! any GPU work.

use crate::error::Result;
use crate::graph::ir::*;
use crate::ops;
use crate::ops::elementwise as ew;

/// One GPU op of a lowered node: reads `inputs` (each optionally viewed with another shape),
/// writes `output` (optionally through a view).
pub struct Step {
    pub node: usize,
    pub label: String,
    pub op: Box<dyn ops::Op>,
    pub inputs: Vec<(ValueId, Option<Vec<usize>>)>,
    pub output: (ValueId, Option<Vec<usize>>),
}

impl From<Unary> for ew::Unary {
    fn from(u: Unary) -> ew::Unary {
        match u {
            Unary::Relu => ew::Unary::Relu,
            Unary::LeakyRelu(alpha) => ew::Unary::LeakyRelu { alpha },
            Unary::Clip(min, max) => ew::Unary::Clip { min, max },
            Unary::Sqrt => ew::Unary::Sqrt,
            Unary::Erf => ew::Unary::Erf,
            Unary::Gelu { tanh: false } => ew::Unary::Gelu,
            Unary::Gelu { tanh: true } => ew::Unary::GeluTanh,
            Unary::Sigmoid => ew::Unary::Sigmoid,
            Unary::Tanh => ew::Unary::Tanh,
        }
    }
}

impl From<Binary> for ew::Binary {
    fn from(b: Binary) -> ew::Binary {
        match b {
            Binary::Add => ew::Binary::Add,
            Binary::Sub => ew::Binary::Sub,
            Binary::Mul => ew::Binary::Mul,
            Binary::Div => ew::Binary::Div,
            Binary::Pow => ew::Binary::Pow,
        }
    }
}

fn req(node: &Node, i: usize) -> Result<ValueId> {
    node.input(i)
        .ok_or_else(|| node.err(format!("input {i} is required")))
}

/// The GPU steps computing node `idx` (empty for views).
pub fn lower(g: &Graph, idx: usize) -> Result<Vec<Step>> {
    let node = &g.nodes[idx];
    let label = format!("{} ({})", node.name, node.op.kind());
    let shape = |v: ValueId| g.values[v].shape.clone();
    let y = node.outputs.first().copied();
    let step = |op: Box<dyn ops::Op>, inputs: Vec<ValueId>| -> Result<Vec<Step>> {
        let out = y.ok_or_else(|| node.err("has no output"))?;
        Ok(vec![Step {
            node: idx,
            label: label.clone(),
            op,
            inputs: inputs.into_iter().map(|v| (v, None)).collect(),
            output: (out, None),
        }])
    };
    let x = || req(node, 0);
    // Every data input of a GPU op must be float32 at run time.
    for v in node.inputs.iter().flatten() {
        if g.values[*v].dtype != DType::F32 && g.values[*v].konst.is_none() && !node.op.is_view() {
            return Err(node.err(format!(
                "input `{}` is {} at run time; GPU ops take float32",
                g.values[*v].name,
                g.values[*v].dtype.name()
            )));
        }
    }
    // Nothing to compute for empty outputs.
    if node
        .outputs
        .iter()
        .all(|&o| g.values[o].shape.iter().product::<usize>() == 0)
    {
        return Ok(vec![]);
    }
    match &node.op {
        _ if node.op.is_view() => Ok(vec![]),
        Op::Conv { w, group, epi } => {
            let xs = shape(x()?);
            let n = xs.len() - 2;
            if n > 2 {
                return Err(node.err(format!("{n}-D convolution (only 1-D and 2-D)")));
            }
            let (kh, pads, stride, dil) = if n == 2 {
                (
                    w.kernel_shape[0],
                    [w.pads[0], w.pads[1], w.pads[2], w.pads[3]],
                    [w.strides[0], w.strides[1]],
                    [w.dilations[0], w.dilations[1]],
                )
            } else {
                (
                    1,
                    [0, w.pads[0], 0, w.pads[1]],
                    [1, w.strides[0]],
                    [1, w.dilations[0]],
                )
            };
            let _ = kh;
            let conv = ops::conv::Conv2d {
                stride,
                dilation: dil,
                pads,
                groups: *group,
                bias: node.input(2).is_some(),
                epilogue: ops::conv::Epilogue {
                    activation: epi.act.map(Into::into),
                    residual: epi.residual.map(|before| {
                        if before {
                            ops::conv::Residual::BeforeActivation
                        } else {
                            ops::conv::Residual::AfterActivation
                        }
                    }),
                },
                // The tiled kernel packs the weights once at prepare time, so weights computed
                // (or fed) at run time take the direct kernel.
                kernel: if node.input(1).is_some_and(|v| g.konst(v).is_some()) {
                    None
                } else {
                    Some(ops::conv::ConvKernel::Direct)
                },
            };
            let view4 = |v: ValueId| -> Option<Vec<usize>> {
                let s = shape(v);
                (n == 1).then(|| vec![s[0], s[1], 1, s[2]])
            };
            let mut inputs = vec![(x()?, view4(x()?)), (req(node, 1)?, view4(req(node, 1)?))];
            if let Some(b) = node.input(2) {
                inputs.push((b, None));
            }
            if let Some(r) = node.input(3) {
                inputs.push((r, view4(r)));
            }
            let out = y.ok_or_else(|| node.err("has no output"))?;
            Ok(vec![Step {
                node: idx,
                label,
                op: Box::new(conv),
                inputs,
                output: (out, view4(out)),
            }])
        }
        Op::ConvTranspose {
            w,
            group,
            output_padding,
            ..
        } => {
            let xs = shape(x()?);
            let n = xs.len() - 2;
            if n > 2 {
                return Err(node.err(format!("{n}-D transposed convolution (only 1-D and 2-D)")));
            }
            // Pads were resolved by shape inference (output_shape and auto_pad included).
            let (pads, stride, dil, op) = if n == 2 {
                (
                    [w.pads[0], w.pads[1], w.pads[2], w.pads[3]],
                    [w.strides[0], w.strides[1]],
                    [w.dilations[0], w.dilations[1]],
                    [output_padding[0], output_padding[1]],
                )
            } else {
                (
                    [0, w.pads[0], 0, w.pads[1]],
                    [1, w.strides[0]],
                    [1, w.dilations[0]],
                    [0, output_padding[0]],
                )
            };
            let ct = ops::conv_transpose::ConvTranspose2d {
                stride,
                dilation: dil,
                pads,
                output_padding: op,
                output_shape: None,
                same_upper: false,
                groups: *group,
                bias: node.input(2).is_some(),
                epilogue: ops::conv::Epilogue::none(),
                // The fast kernels pack the weights at prepare time (the phase path the bias
                // too), so run-time weights take the direct kernel, a run-time bias the s2 one.
                kernel: if !node.input(1).is_some_and(|v| g.konst(v).is_some()) {
                    Some(ops::conv_transpose::ConvTransposeKernel::Direct)
                } else if node.input(2).is_some_and(|v| g.konst(v).is_none()) {
                    Some(ops::conv_transpose::ConvTransposeKernel::S2)
                } else {
                    None
                },
            };
            let view4 = |v: ValueId| -> Option<Vec<usize>> {
                let s = shape(v);
                (n == 1).then(|| vec![s[0], s[1], 1, s[2]])
            };
            let mut inputs = vec![(x()?, view4(x()?)), (req(node, 1)?, view4(req(node, 1)?))];
            if let Some(b) = node.input(2) {
                inputs.push((b, None));
            }
            let out = y.ok_or_else(|| node.err("has no output"))?;
            Ok(vec![Step {
                node: idx,
                label,
                op: Box::new(ct),
                inputs,
                output: (out, view4(out)),
            }])
        }
        Op::MatMul => {
            let mut ins = vec![x()?, req(node, 1)?];
            if let Some(b) = node.input(2) {
                ins.push(b);
            }
            step(
                Box::new(ops::matmul::MatMul {
                    bias: node.input(2).is_some(),
                    epilogue: ops::conv::Epilogue::none(),
                }),
                ins,
            )
        }
        Op::Gemm {
            alpha,
            beta,
            trans_a,
            trans_b,
        } => {
            let mut ins = vec![x()?, req(node, 1)?];
            if let Some(c) = node.input(2) {
                ins.push(c);
            }
            let op = ops::matmul::Gemm {
                alpha: *alpha,
                beta: *beta,
                trans_a: *trans_a,
                trans_b: *trans_b,
                c: node.input(2).is_some(),
                epilogue: ops::conv::Epilogue::none(),
            };
            step(Box::new(op), ins)
        }
        Op::Unary(u) => step(Box::new(ew::Unary::from(*u)), vec![x()?]),
        Op::Binary(b) => step(Box::new(ew::Binary::from(*b)), vec![x()?, req(node, 1)?]),
        Op::Concat { axis } => {
            let a = norm_axis(node, *axis, shape(x()?).len())?;
            let ins: Vec<ValueId> = node.inputs.iter().flatten().copied().collect();
            step(Box::new(ops::concat::Concat { axis: a as i64 }), ins)
        }
        Op::Split { axis, split, .. } => {
            let xs = shape(x()?);
            let a = norm_axis(node, *axis, xs.len())?;
            let mut steps = Vec::new();
            let mut start = 0i64;
            for (k, &len) in split.iter().enumerate() {
                let mut starts = vec![0i64; xs.len()];
                starts[a] = start;
                start += len as i64;
                let out = node.outputs[k];
                if len == 0 {
                    continue;
                }
                let op = ops::layout::StridedCopy::Slice {
                    starts,
                    steps: vec![1; xs.len()],
                    out: shape(out),
                };
                steps.push(Step {
                    node: idx,
                    label: label.clone(),
                    op: Box::new(op),
                    inputs: vec![(x()?, None)],
                    output: (out, None),
                });
            }
            Ok(steps)
        }
        Op::Slice { starts, steps, .. } => {
            let out = shape(y.unwrap_or(0));
            if out.iter().product::<usize>() == 0 {
                return Ok(vec![]);
            }
            step(
                Box::new(ops::layout::StridedCopy::Slice {
                    starts: starts.clone(),
                    steps: steps.clone(),
                    out,
                }),
                vec![x()?],
            )
        }
        Op::Transpose { perm } => step(
            Box::new(ops::layout::StridedCopy::Transpose { perm: perm.clone() }),
            vec![x()?],
        ),
        Op::Expand => step(
            Box::new(ops::layout::StridedCopy::Expand {
                out: shape(y.unwrap_or(0)),
            }),
            vec![x()?],
        ),
        Op::Gather { axis } => {
            let xs = shape(x()?);
            let a = norm_axis(node, *axis, xs.len())?;
            let iv = req(node, 1)?;
            let Some(idx_t) = g.konst(iv) else {
                return Err(
                    node.err("indices computed at run time (only constant indices are supported)")
                );
            };
            step(
                Box::new(ops::layout::Gather {
                    axis: a,
                    indices: idx_t.as_i64(),
                    indices_shape: idx_t.shape.clone(),
                }),
                vec![x()?],
            )
        }
        Op::MaxPool { w, .. } | Op::AveragePool { w, .. } => {
            let kind = match &node.op {
                Op::AveragePool {
                    count_include_pad, ..
                } => ops::pool::PoolKind::Average {
                    count_include_pad: *count_include_pad,
                },
                _ => ops::pool::PoolKind::Max,
            };
            let out = shape(y.unwrap_or(0));
            let p = ops::pool::Pool {
                kind,
                kernel: w.kernel_shape.clone(),
                strides: w.strides.clone(),
                pads: w.pads.clone(),
                dilations: w.dilations.clone(),
                out_spatial: out[2..].to_vec(),
            };
            step(Box::new(p), vec![x()?])
        }
        Op::GlobalAveragePool => {
            let r = shape(x()?).len();
            step(
                Box::new(ops::reduce::ReduceMean {
                    axes: (2..r).collect(),
                    keepdims: true,
                }),
                vec![x()?],
            )
        }
        Op::ReduceMean { .. } => {
            let op = ops::reduce::ReduceMean::from_ir(node, &shape(x()?))?;
            if op.axes.is_empty() {
                return step(Box::new(ew::Unary::Identity), vec![x()?]);
            }
            step(Box::new(op), vec![x()?])
        }
        Op::Resize(r) => {
            let op = ops::resize::Resize {
                mode: r.mode,
                coord: r.coord,
                nearest: r.nearest,
                scales: r.scales.clone(),
                roi: r.roi.clone(),
                extrapolation_value: r.extrapolation_value,
                cubic_coeff_a: r.cubic_coeff_a,
                exclude_outside: r.exclude_outside,
                out_shape: shape(y.unwrap_or(0)),
            };
            step(Box::new(op), vec![x()?])
        }
        Op::Softmax { axis, legacy } => step(
            Box::new(ops::softmax::Softmax {
                axis: *axis,
                log: false,
                coerce_2d: *legacy,
            }),
            vec![x()?],
        ),
        Op::LayerNorm { axis, epsilon } => {
            let mut ins = vec![x()?, req(node, 1)?];
            if let Some(b) = node.input(2) {
                ins.push(b);
            }
            let mut steps = step(
                Box::new(ops::norm::LayerNorm {
                    axis: *axis,
                    epsilon: *epsilon,
                }),
                ins,
            )?;
            // Optional Mean / InvStdDev outputs.
            let a = norm_axis(node, *axis, shape(x()?).len())?;
            for (k, &o) in node.outputs.iter().enumerate().skip(1) {
                let op = ops::reduce::RowStats {
                    axis: a,
                    inv_std: k == 2,
                    epsilon: *epsilon,
                };
                steps.push(Step {
                    node: idx,
                    label: label.clone(),
                    op: Box::new(op),
                    inputs: vec![(x()?, None)],
                    output: (o, None),
                });
            }
            Ok(steps)
        }
        Op::ArgMax {
            axis,
            keepdims,
            select_last_index,
        } => step(
            Box::new(ops::argmax::ArgMax {
                axis: *axis,
                keepdims: *keepdims,
                select_last_index: *select_last_index,
                min: false,
            }),
            vec![x()?],
        ),
        Op::GridSample {
            mode,
            padding,
            align_corners,
        } => {
            let op = ops::warp::GridSample {
                mode: match mode {
                    0 => ops::warp::Interp::Bilinear,
                    1 => ops::warp::Interp::Nearest,
                    _ => ops::warp::Interp::Bicubic,
                },
                padding: match padding {
                    GridPadding::Zeros => ops::warp::Padding::Zeros,
                    GridPadding::Border => ops::warp::Padding::Border,
                    GridPadding::Reflection => ops::warp::Padding::Reflection,
                },
                align_corners: *align_corners,
            };
            step(Box::new(op), vec![x()?, req(node, 1)?])
        }
        Op::IpmWarp {
            out_h,
            out_w,
            nearest,
        } => {
            let op = ops::warp::IpmWarp {
                out_h: *out_h,
                out_w: *out_w,
                mode: if *nearest {
                    ops::warp::Interp::Nearest
                } else {
                    ops::warp::Interp::Bilinear
                },
                padding: ops::warp::Padding::Zeros,
                align_corners: false,
            };
            step(Box::new(op), vec![x()?, req(node, 1)?])
        }
        Op::TokenAttention { heads, scale } => step(
            Box::new(ops::token_attention::TokenAttention {
                heads: *heads,
                scale: *scale,
            }),
            vec![x()?, req(node, 1)?, req(node, 2)?],
        ),
        Op::BatchNorm { epsilon } => {
            let ins: Vec<ValueId> = (0..5).map(|i| req(node, i)).collect::<Result<_>>()?;
            step(Box::new(ops::norm::BatchNorm { epsilon: *epsilon }), ins)
        }
        other => Err(node.err(format!("{} has no GPU kernel in this build", other.kind()))),
    }
}
