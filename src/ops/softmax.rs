//! Softmax and LogSoftmax along one axis (ONNX opset 13 semantics; `coerce_2d` gives the
//! opset < 13 behaviour of flattening the dims from `axis` on into one), numerically stable
//! (the row maximum is subtracted before `exp`).

use crate::error::{Error, Result};
use std::sync::Arc;

use crate::gpu::{Context, Pipeline};
use crate::ops::divide::Division;
use crate::ops::{dispatch_grid, expect_inputs, fits_u32, non_empty, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, GpuTensor, Tensor};

const WG: u32 = 64;

/// `axis` (negative counts from the end) of a rank-`rank` tensor as an index, or an error
/// naming the op.
pub fn normalize_axis(op: &str, axis: i64, rank: usize) -> Result<usize> {
    let r = rank as i64;
    let a = if axis < 0 { axis + r } else { axis };
    if a < 0 || a >= r {
        return Err(Error::invalid(
            op,
            format!("axis {axis} is out of range for a rank-{rank} tensor"),
        ));
    }
    Ok(a as usize)
}

/// The tensor as [outer, len, inner] around `axis`: (prod of dims before, dim, prod after).
pub fn split_at_axis(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    (
        numel(&shape[..axis]),
        shape[axis],
        numel(&shape[axis + 1..]),
    )
}

crate::wgsl_struct! {
    /// The uniform of the one-value-a-row kernels (argmax.wgsl, softmax.wgsl).
    pub(crate) struct RowParams {
        rows: u32,
        len: u32,
        inner: u32,
        _pad: u32,
    }
}

/// The input check of the row kernels: one input x, not empty, indexable with u32, `axis` in
/// its range; the axis normalized.
pub(crate) fn row_input(op: &str, inputs: &[&[usize]], axis: i64) -> Result<usize> {
    expect_inputs(op, inputs.len(), 1, 1)?;
    non_empty(op, "x", inputs[0])?;
    fits_u32(op, "x", inputs[0])?;
    normalize_axis(op, axis, inputs[0].len())
}

/// The one dispatch of a `common/rows.wgsl` kernel without extra parameters (ArgMax, Softmax):
/// `x` viewed as [outer, len, inner], one invocation per (outer, inner) row, WG a workgroup.
pub(crate) fn rows_dispatch(
    ctx: &Context,
    label: &str,
    pipeline: &Arc<Pipeline>,
    [x, y]: [&GpuTensor; 2],
    (outer, len, inner): (usize, usize, usize),
) -> Result<Prepared> {
    let rows = (outer * inner) as u32;
    let params = RowParams {
        rows,
        len: len as u32,
        inner: inner as u32,
        _pad: 0,
    };
    dispatch_grid(ctx, label, pipeline, &[x, y], &params, rows.div_ceil(WG)).map(Prepared::one)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Softmax {
    /// ONNX `axis` (default -1); negative counts from the end.
    pub axis: i64,
    /// LogSoftmax instead of Softmax.
    pub log: bool,
    /// Opset < 13: normalise over all dims from `axis` on, flattened into one.
    pub coerce_2d: bool,
}

impl Softmax {
    pub fn new(axis: i64) -> Softmax {
        Softmax {
            axis,
            log: false,
            coerce_2d: false,
        }
    }
    fn op_name(&self) -> &'static str {
        if self.log {
            "LogSoftmax"
        } else {
            "Softmax"
        }
    }
    /// (outer, len, inner) of the rows this op normalises.
    fn layout(&self, shape: &[usize]) -> Result<(usize, usize, usize)> {
        let a = normalize_axis(self.op_name(), self.axis, shape.len())?;
        let (outer, len, inner) = split_at_axis(shape, a);
        Ok(if self.coerce_2d {
            (outer, len * inner, 1)
        } else {
            (outer, len, inner)
        })
    }
}

impl Op for Softmax {
    fn name(&self) -> &str {
        self.op_name()
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs(self.op_name(), inputs.len(), 1, 1)?;
        non_empty(self.op_name(), "x", inputs[0])?;
        fits_u32(self.op_name(), "x", inputs[0])?;
        self.layout(inputs[0])?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&[&inputs[0].shape])?;
        let layout = self.layout(&inputs[0].shape)?;
        let consts = [("LOG", self.log as u32 as f64)];
        let (outer, len, inner) = layout;
        // vec4 entries where whole vec4s line up: across 4 rows (inner % 4) or along a row.
        let (entry, layout) = if inner % 4 == 0 {
            ("main_cols4", (outer, len, inner / 4))
        } else if inner == 1 && len % 4 == 0 {
            ("main_row4", layout)
        } else {
            ("main", layout)
        };
        let steps = if entry == "main_row4" { len / 4 } else { len };
        crate::ops::check_row_steps(ctx, self.op_name(), len, steps)?;
        let p = ctx.pipeline(&shader!("softmax"), entry, &consts)?;
        rows_dispatch(ctx, self.op_name(), &p, [inputs[0], outputs[0]], layout)
    }
    fn divide(&self, inputs: &[&[usize]]) -> Option<Division> {
        let a = normalize_axis(self.op_name(), self.axis, inputs.first()?.len()).ok()?;
        Division::leading(inputs, a)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        self.output_shapes(&[&x.shape])?;
        let (outer, len, inner) = self.layout(&x.shape)?;
        let mut y = vec![0f32; x.numel()];
        for o in 0..outer {
            for i in 0..inner {
                let idx = |k: usize| (o * len + k) * inner + i;
                let m = (0..len)
                    .map(|k| x.data[idx(k)])
                    .fold(f32::NEG_INFINITY, f32::max);
                // f64 sum: an independent, more accurate reference than the shader's f32 one
                let s: f64 = (0..len).map(|k| ((x.data[idx(k)] - m) as f64).exp()).sum();
                for k in 0..len {
                    let d = (x.data[idx(k)] - m) as f64;
                    y[idx(k)] = if self.log {
                        (d - s.ln()) as f32
                    } else {
                        (d.exp() / s) as f32
                    };
                }
            }
        }
        Ok(vec![Tensor {
            shape: x.shape.clone(),
            data: y,
        }])
    }
}

// ---- The graph node: ONNX `Softmax` is this op ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::DType;

impl Softmax {
    /// ONNX `Softmax` and `LogSoftmax`. Opset < 13: default axis 1 and the dims from `axis` on
    /// flattened into one.
    pub fn from_onnx(n: &OnnxNode) -> Built<Softmax> {
        let legacy = n.opset < 13;
        Ok(Softmax {
            axis: n.attrs.int("axis", if legacy { 1 } else { -1 }),
            log: n.op_type == "LogSoftmax",
            coerce_2d: legacy,
        })
    }
}

impl GraphOp for Softmax {
    fn kind(&self) -> &'static str {
        if self.log {
            "LogSoftmax"
        } else {
            "Softmax"
        }
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        cx.axis(self.axis, x.len())?;
        Ok(vec![(x.to_vec(), DType::F32)])
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0])])
    }
}
