//! ArgMax (and ArgMin) along one axis, u32 indices (DType::U32): the classifier's
//! [N, C, H, W] -> [N, 1, H, W] class map is `ArgMax { axis: 1, keepdims: true, .. }`.
//! ONNX semantics: ties give the first index unless `select_last_index`; `keepdims` keeps the
//! reduced axis as size 1.

use crate::error::Result;
use crate::gpu::Context;
use crate::ops::softmax::{normalize_axis, row_input, rows_dispatch, split_at_axis};
use crate::ops::{Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{DType, Tensor};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArgMax {
    /// ONNX `axis` (default 0; the class axis of NCHW logits is 1).
    pub axis: i64,
    /// ONNX `keepdims` (default true).
    pub keepdims: bool,
    /// ONNX `select_last_index` (default false: ties give the first index).
    pub select_last_index: bool,
    /// ArgMin instead of ArgMax.
    pub min: bool,
}

impl ArgMax {
    /// Class map of NCHW logits: argmax over channels, [N, C, H, W] -> [N, 1, H, W].
    pub fn channels() -> ArgMax {
        ArgMax {
            axis: 1,
            keepdims: true,
            select_last_index: false,
            min: false,
        }
    }
    fn op_name(&self) -> &'static str {
        if self.min {
            "ArgMin"
        } else {
            "ArgMax"
        }
    }
}

impl Op for ArgMax {
    fn name(&self) -> &str {
        self.op_name()
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let a = row_input(self.op_name(), inputs, self.axis)?;
        let mut out = inputs[0].to_vec();
        if self.keepdims {
            out[a] = 1;
        } else {
            out.remove(a);
        }
        Ok(vec![out])
    }
    fn output_dtype(&self, _i: usize) -> DType {
        DType::U32
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.output_shapes(&[&inputs[0].shape])?;
        let a = normalize_axis(self.op_name(), self.axis, inputs[0].shape.len())?;
        let layout = split_at_axis(&inputs[0].shape, a);
        crate::ops::check_row_steps(ctx, self.op_name(), layout.1, layout.1)?;
        let consts = [
            ("LAST", self.select_last_index as u32 as f64),
            ("MIN", self.min as u32 as f64),
        ];
        let p = ctx.pipeline(&shader!("argmax"), "main", &consts)?;
        rows_dispatch(ctx, self.op_name(), &p, [inputs[0], outputs[0]], layout)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let out = self.output_shapes(&[&x.shape])?.remove(0);
        let a = normalize_axis(self.op_name(), self.axis, x.shape.len())?;
        let (outer, len, inner) = split_at_axis(&x.shape, a);
        let mut data = Vec::with_capacity(outer * inner);
        for o in 0..outer {
            for i in 0..inner {
                let vals = (0..len).map(|k| x.data[(o * len + k) * inner + i]);
                let mut best = (0usize, f32::NAN);
                for (k, v) in vals.enumerate() {
                    let better = if self.min { v < best.1 } else { v > best.1 };
                    if k == 0 || better || (self.select_last_index && v == best.1) {
                        best = (k, v);
                    }
                }
                data.push(best.0 as f32);
            }
        }
        Ok(vec![Tensor { shape: out, data }])
    }
}

// ---- The graph node: ONNX `ArgMax` and `ArgMin` are this op (int64 indices in the graph) ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};

impl ArgMax {
    pub fn from_onnx(n: &OnnxNode) -> Built<ArgMax> {
        Ok(ArgMax {
            axis: n.attrs.int("axis", 0),
            keepdims: n.attrs.int("keepdims", 1) != 0,
            select_last_index: n.flag("select_last_index"),
            min: n.op_type == "ArgMin",
        })
    }
}

impl GraphOp for ArgMax {
    fn kind(&self) -> &'static str {
        self.op_name()
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        let a = cx.axis(self.axis, x.len())?;
        self.axis = a as i64;
        let mut out = x.to_vec();
        if self.keepdims {
            out[a] = 1;
        } else {
            out.remove(a);
        }
        Ok(vec![(out, DType::I64)])
    }
    fn index_outputs(&self) -> &'static [usize] {
        &[0]
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0])])
    }
}
