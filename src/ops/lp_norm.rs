//! ONNX LpNormalization: x divided by its L1 (p = 1) or L2 (p = 2) norm along one axis. One
//! invocation per row of the tensor viewed as [outer, len, inner] (two passes: the norm, the
//! write), the rows entry shared with softmax and argmax.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::softmax::{normalize_axis, split_at_axis};
use crate::ops::{dispatch_grid, expect_inputs, non_empty, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, shape_str, DType, Tensor};

const WG: u32 = 64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LpNorm {
    /// The axis (negative counts from the end; ONNX default -1).
    pub axis: i64,
    /// 1 or 2.
    pub p: u32,
}

crate::wgsl_struct! {
    pub(crate) struct LpNormParams {
        rows: u32,
        len: u32,
        inner: u32,
        _pad: u32,
    }
}

impl Op for LpNorm {
    fn name(&self) -> &str {
        "LpNormalization"
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let op = "LpNormalization";
        expect_inputs(op, inputs.len(), 1, 1)?;
        let x = inputs[0];
        non_empty(op, "x", x)?;
        if numel(x) > u32::MAX as usize {
            return Err(Error::shape(
                op,
                "x",
                "fewer than 2^32 elements",
                shape_str(x),
            ));
        }
        if self.p != 1 && self.p != 2 {
            return Err(Error::invalid(
                op,
                format!("p must be 1 or 2, not {}", self.p),
            ));
        }
        normalize_axis(op, self.axis, x.len())?;
        Ok(vec![x.to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&[&inputs[0].shape])?;
        let a = normalize_axis("LpNormalization", self.axis, inputs[0].shape.len())?;
        let (outer, len, inner) = split_at_axis(&inputs[0].shape, a);
        let rows = (outer * inner) as u32;
        let p = ctx.pipeline(&shader!("lp_norm"), "main", &[("P", self.p as f64)])?;
        let params = LpNormParams {
            rows,
            len: len as u32,
            inner: inner as u32,
            _pad: 0,
        };
        dispatch_grid(
            ctx,
            "LpNormalization",
            &p,
            &[inputs[0], outputs[0]],
            &params,
            rows.div_ceil(WG),
        )
        .map(Prepared::one)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        self.output_shapes(&[&x.shape])?;
        let a = normalize_axis("LpNormalization", self.axis, x.shape.len())?;
        let (outer, len, inner) = split_at_axis(&x.shape, a);
        let mut y = vec![0f32; x.numel()];
        for o in 0..outer {
            for i in 0..inner {
                let idx = |k: usize| (o * len + k) * inner + i;
                let vals = (0..len).map(|k| x.data[idx(k)] as f64);
                let norm = if self.p == 1 {
                    vals.map(f64::abs).sum::<f64>()
                } else {
                    vals.map(|v| v * v).sum::<f64>().sqrt()
                };
                for k in 0..len {
                    y[idx(k)] = (x.data[idx(k)] as f64 / norm) as f32;
                }
            }
        }
        Ok(vec![Tensor {
            shape: x.shape.clone(),
            data: y,
        }])
    }
}

// ---- The graph node: ONNX `LpNormalization` is this op ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};

impl LpNorm {
    pub fn from_onnx(n: &OnnxNode) -> Built<LpNorm> {
        let p = n.attrs.int("p", 2);
        if p != 1 && p != 2 {
            return Err(format!("p must be 1 or 2, not {p}"));
        }
        Ok(LpNorm {
            axis: n.attrs.int("axis", -1),
            p: p as u32,
        })
    }
}

impl GraphOp for LpNorm {
    fn kind(&self) -> &'static str {
        "LpNormalization"
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        self.axis = cx.axis(self.axis, x.len())? as i64;
        Ok(vec![(x.to_vec(), DType::F32)])
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0])])
    }
}
