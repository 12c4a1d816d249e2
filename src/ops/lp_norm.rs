//! ONNX LpNormalization: x divided by its L1 (p = 1) or L2 (p = 2) norm along one axis. One
//! invocation per row of the tensor viewed as [outer, len, inner] (two passes: the norm, the
//! write), the rows entry shared with softmax and argmax.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::softmax::{normalize_axis, row_input, rows_dispatch, split_at_axis};
use crate::ops::{cpu_one, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{DType, Tensor};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LpNorm {
    /// The axis (negative counts from the end; ONNX default -1).
    pub axis: i64,
    /// 1 or 2.
    pub p: u32,
}

impl Op for LpNorm {
    crate::op_name!("LpNormalization");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        if self.p != 1 && self.p != 2 {
            return Err(Error::invalid(
                "LpNormalization",
                format!("p must be 1 or 2, not {}", self.p),
            ));
        }
        row_input("LpNormalization", inputs, self.axis)?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&[&inputs[0].shape])?;
        let a = normalize_axis("LpNormalization", self.axis, inputs[0].shape.len())?;
        let layout = split_at_axis(&inputs[0].shape, a);
        // Two passes over the row: its norm, then the division.
        crate::ops::check_row_steps(ctx, "LpNormalization", layout.1, 2 * layout.1)?;
        let p = ctx.pipeline(&shader!("lp_norm"), "main", &[("P", self.p as f64)])?;
        rows_dispatch(ctx, "LpNormalization", &p, [inputs[0], outputs[0]], layout)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        cpu_one(self, inputs, |x| {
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
                        // A zero row stays zero, as the onnx reference computes.
                        y[idx(k)] = if norm == 0.0 {
                            0.0
                        } else {
                            (x.data[idx(k)] as f64 / norm) as f32
                        };
                    }
                }
            }
            Ok(y)
        })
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
    crate::node_kind!("LpNormalization");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        self.axis = cx.axis(self.axis, x.len())? as i64;
        Ok(vec![(x.to_vec(), DType::F32)])
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0])])
    }
}
