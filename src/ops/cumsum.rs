//! ONNX CumSum: the running sum along one axis (`exclusive`: each element left out of its own
//! sum; `reverse`: summed from the end). The kernel runs one invocation per row of the tensor
//! viewed as [outer, len, inner] (neighbouring invocations take neighbouring `inner` elements),
//! a sequential f32 scan; the CPU twin sums in f64.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::softmax::{normalize_axis, row_input, rows_dispatch, split_at_axis};
use crate::ops::{cpu_one, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::Tensor;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CumSum {
    /// The axis (negative counts from the end).
    pub axis: i64,
    pub exclusive: bool,
    pub reverse: bool,
}

impl CumSum {
    /// The scan of one row, `at(k)` its k-th element, into `put(k, value)`, in f64.
    fn scan(&self, len: usize, at: impl Fn(usize) -> f64, mut put: impl FnMut(usize, f64)) {
        let mut acc = 0f64;
        for j in 0..len {
            let k = if self.reverse { len - 1 - j } else { j };
            if self.exclusive {
                put(k, acc);
                acc += at(k);
            } else {
                acc += at(k);
                put(k, acc);
            }
        }
    }
    /// The op on any element type, through f64 (exact for the integers of CumSum's tests).
    pub fn apply_f64(&self, shape: &[usize], x: &[f64]) -> Result<Vec<f64>> {
        let a = normalize_axis("CumSum", self.axis, shape.len())?;
        let (outer, len, inner) = split_at_axis(shape, a);
        let mut y = vec![0f64; x.len()];
        for o in 0..outer {
            for i in 0..inner {
                let idx = |k: usize| (o * len + k) * inner + i;
                self.scan(len, |k| x[idx(k)], |k, v| y[idx(k)] = v);
            }
        }
        Ok(y)
    }
}

impl Op for CumSum {
    crate::op_name!("CumSum");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        row_input("CumSum", inputs, self.axis)?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let a = row_input("CumSum", &[&inputs[0].shape], self.axis)?;
        let consts = [
            ("EXCLUSIVE", self.exclusive as u32 as f64),
            ("REVERSE", self.reverse as u32 as f64),
        ];
        let p = ctx.pipeline(&shader!("cumsum"), "main", &consts)?;
        let layout = split_at_axis(&inputs[0].shape, a);
        crate::ops::check_row_steps(ctx, "CumSum", layout.1, layout.1)?;
        rows_dispatch(ctx, "CumSum", &p, [inputs[0], outputs[0]], layout)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        cpu_one(self, inputs, |x| {
            let v: Vec<f64> = x.data.iter().map(|&v| v as f64).collect();
            let y = self.apply_f64(&x.shape, &v)?;
            Ok(y.into_iter().map(|v| v as f32).collect())
        })
    }
}

// ---- The graph node: ONNX `CumSum` (the axis is input 1, a scalar read on the host) ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::{DType, Data, HostTensor};

#[derive(Clone, Debug, PartialEq)]
pub struct CumSumNode {
    /// After `infer`: the normalized axis.
    pub axis: Option<i64>,
    pub exclusive: bool,
    pub reverse: bool,
}

impl CumSumNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<CumSumNode> {
        let flag = |k: &str| match n.attrs.int(k, 0) {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(format!("{k} must be 0 or 1, not {v}")),
        };
        Ok(CumSumNode {
            axis: None,
            exclusive: flag("exclusive")?,
            reverse: flag("reverse")?,
        })
    }
    fn op(&self, cx: &NodeCx) -> Result<CumSum> {
        let axis = self
            .axis
            .ok_or_else(|| cx.err("the axis (input 1) is not known"))?;
        Ok(CumSum {
            axis,
            exclusive: self.exclusive,
            reverse: self.reverse,
        })
    }
}

impl GraphOp for CumSumNode {
    crate::node_kind!("CumSum", host: 1);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        cx.input(1)?;
        let axis = cx.const_ints(1, "axis")?.unwrap_or_default();
        let [a] = axis[..] else {
            return Err(cx.err(format!(
                "the axis (input 1) must hold one value, got {}",
                axis.len()
            )));
        };
        self.axis = Some(cx.axis(a, x.shape.len())? as i64);
        let dtype = if x.dtype == DType::I64 {
            DType::I64
        } else {
            DType::F32
        };
        Ok(vec![(x.shape.to_vec(), dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(x) = cx.konst(0) else {
            return Ok(None);
        };
        let op = self.op(cx)?;
        let err = |e: Error| cx.err(e.to_string());
        let data = match &x.data {
            Data::I64(v) => {
                let f: Vec<f64> = v.iter().map(|&v| v as f64).collect();
                let y = op.apply_f64(&x.shape, &f).map_err(err)?;
                Data::I64(y.into_iter().map(|v| v as i64).collect())
            }
            Data::F32(v) => {
                let f: Vec<f64> = v.iter().map(|&v| v as f64).collect();
                let y = op.apply_f64(&x.shape, &f).map_err(err)?;
                Data::F32(y.into_iter().map(|v| v as f32).collect())
            }
        };
        Ok(Some(vec![HostTensor {
            shape: x.shape.clone(),
            data,
        }]))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(self.op(cx)?, [0])])
    }
}
