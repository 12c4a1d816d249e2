//! OneHot: indices (input 0, any numeric type, run time or constant) -> a one-hot axis of size
//! `depth` (input 1, read on the host) inserted at `axis`, holding `values` = [off, on]
//! (input 2). Negative indices count from depth; indices outside [-depth, depth) give an
//! all-off row. shaders/one_hot.wgsl on the GPU.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::softmax::split_at_axis;
use crate::ops::{dispatch_grid, expect_inputs, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, Data, HostTensor, Tensor};

const WG: u32 = 256;

/// The kernel: `axis` already resolved against the output's rank.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OneHot {
    pub axis: usize,
    pub depth: usize,
}

crate::wgsl_struct! {
    pub(crate) struct OneHotParams {
        n: u32,
        depth: u32,
        inner: u32,
        _p: u32,
    }
}

impl OneHot {
    fn out_shape(&self, ind: &[usize]) -> Result<Vec<usize>> {
        if self.axis > ind.len() {
            return Err(Error::invalid(
                "OneHot",
                format!("axis {} of a rank-{} output", self.axis, ind.len() + 1),
            ));
        }
        let mut out = ind.to_vec();
        out.insert(self.axis, self.depth);
        Ok(out)
    }
    /// For every output element, whether it is `on`, from the indices as f64.
    fn hot(&self, ind_shape: &[usize], ind: &[f64]) -> Result<Vec<bool>> {
        let out = self.out_shape(ind_shape)?;
        let (outer, depth, inner) = split_at_axis(&out, self.axis);
        let mut v = Vec::with_capacity(numel(&out));
        for o in 0..outer {
            for d in 0..depth {
                for i in 0..inner {
                    let mut j = ind[o * inner + i].trunc() as i64;
                    if j < 0 {
                        j += depth as i64;
                    }
                    v.push(j == d as i64);
                }
            }
        }
        Ok(v)
    }
}

impl Op for OneHot {
    crate::op_name!("OneHot");
    /// Inputs: indices, values ([off, on]).
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("OneHot", inputs.len(), 2, 2)?;
        if numel(inputs[1]) != 2 {
            return Err(Error::shape(
                "OneHot",
                "values",
                "2 values",
                format!("{:?}", inputs[1]),
            ));
        }
        Ok(vec![self.out_shape(inputs[0])?])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let out = self
            .output_shapes(&[&inputs[0].shape, &inputs[1].shape])?
            .remove(0);
        let n = numel(&out) as u32;
        if n == 0 {
            return Ok(Prepared::default());
        }
        let (_, _, inner) = split_at_axis(&out, self.axis);
        let p = OneHotParams {
            n,
            depth: self.depth as u32,
            inner: inner as u32,
            _p: 0,
        };
        let pipe = ctx.pipeline(&shader!("one_hot"), "main", &[])?;
        dispatch_grid(
            ctx,
            "OneHot",
            &pipe,
            &[inputs[0], inputs[1], outputs[0]],
            &p,
            n.div_ceil(WG),
        )
        .map(Prepared::one)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (ind, vals) = (inputs[0], inputs[1]);
        let out = self.output_shapes(&[&ind.shape, &vals.shape])?.remove(0);
        let ind64: Vec<f64> = ind.data.iter().map(|&v| v as f64).collect();
        let data = self
            .hot(&ind.shape, &ind64)?
            .into_iter()
            .map(|h| vals.data[h as usize])
            .collect();
        Ok(vec![Tensor { shape: out, data }])
    }
}

// ---- The graph node: ONNX `OneHot` (depth resolved by `infer`) ----

#[derive(Clone, Debug, PartialEq)]
pub struct OneHotNode {
    pub axis: i64,
    pub depth: usize,
}

impl OneHotNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<OneHotNode> {
        Ok(OneHotNode {
            axis: n.attrs.int("axis", -1),
            depth: 0,
        })
    }
    fn kernel(&self, cx: &NodeCx) -> Result<OneHot> {
        let r = cx.shape(0)?.len() + 1;
        Ok(OneHot {
            axis: cx.axis(self.axis, r)?,
            depth: self.depth,
        })
    }
}

impl GraphOp for OneHotNode {
    crate::node_kind!("OneHot", host: 1);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let depth = cx.required_floats(1, "depth")?;
        let [d] = depth[..] else {
            return Err(cx.err(format!("depth must hold one value, got {depth:?}")));
        };
        if d < 1.0 {
            return Err(cx.err(format!("depth {d} must be at least 1")));
        }
        self.depth = d as usize;
        let values = cx.input(2)?;
        if numel(values.shape) != 2 {
            return Err(cx.err(format!(
                "values must hold 2 values [off, on], got shape {:?}",
                values.shape
            )));
        }
        let k = self.kernel(cx)?;
        Ok(vec![(k.out_shape(cx.shape(0)?)?, values.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let (Some(ind), Some(vals)) = (cx.konst(0), cx.konst(2)) else {
            return Ok(None);
        };
        let ind64: Vec<f64> = match &ind.data {
            Data::F32(v) => v.iter().map(|&x| x as f64).collect(),
            Data::I64(v) => v.iter().map(|&x| x as f64).collect(),
        };
        let hot = self.kernel(cx)?.hot(&ind.shape, &ind64)?;
        let offsets: Vec<usize> = hot.iter().map(|&h| h as usize).collect();
        cx.folded(vals.data.pick(&offsets))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(self.kernel(cx)?, [0, 2])])
    }
}
