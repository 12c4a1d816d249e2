//! GatherElements: out[i] = data[i with its `axis` coordinate replaced by indices[i]] (the
//! output has the indices' shape; negative indices count from the end). The indices are input
//! 1, read on the host (like Gather's), which resolves every output element to its source
//! offset; on the GPU the Gather kernel reads those (`layout::offsets_gather`).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::layout::{offsets_gather, step_index, strides, MAX_RANK};
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::{expect_inputs, Op, Prepared, Tensors};
use crate::tensor::{numel, HostTensor, Tensor};

/// Source offsets of every output element of a GatherElements of `x` along `axis`, checking
/// the indices (shape and range); `Err` is the message.
pub fn gather_elements_offsets(
    x: &[usize],
    axis: usize,
    indices: &[i64],
    ishape: &[usize],
) -> std::result::Result<Vec<usize>, String> {
    let r = x.len();
    if ishape.len() != r || numel(ishape) != indices.len() {
        return Err(format!(
            "indices of shape {ishape:?} must have the rank of data {x:?}"
        ));
    }
    if let Some(k) = (0..r).find(|&k| k != axis && ishape[k] > x[k]) {
        return Err(format!(
            "indices {ishape:?} exceed data {x:?} along axis {k}"
        ));
    }
    let st = strides(x);
    let d = x[axis] as i64;
    let mut idx = vec![0usize; r];
    let mut out = Vec::with_capacity(indices.len());
    for &j in indices {
        let j = if j < 0 { j + d } else { j };
        if !(0..d).contains(&j) {
            return Err(format!(
                "index {j} is out of range for axis {axis} of size {d}"
            ));
        }
        let mut s = 0i64;
        for k in 0..r {
            let c = if k == axis { j } else { idx[k] as i64 };
            s += c * st[k];
        }
        out.push(s as usize);
        step_index(&mut idx, ishape);
    }
    Ok(out)
}

/// The kernel: constant indices (negative allowed) of shape `indices_shape` along `axis`.
#[derive(Clone, Debug, PartialEq)]
pub struct GatherElements {
    pub axis: usize,
    pub indices: Vec<i64>,
    pub indices_shape: Vec<usize>,
}

impl GatherElements {
    fn offsets(&self, x: &[usize]) -> Result<Vec<usize>> {
        if self.axis >= x.len() || x.len() > MAX_RANK {
            return Err(Error::invalid(
                "GatherElements",
                format!("axis {} of data {x:?} (rank at most {MAX_RANK})", self.axis),
            ));
        }
        gather_elements_offsets(x, self.axis, &self.indices, &self.indices_shape)
            .map_err(|m| Error::invalid("GatherElements", m))
    }
}

impl Op for GatherElements {
    crate::op_name!("GatherElements");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("GatherElements", inputs.len(), 1, 1)?;
        self.offsets(inputs[0])?;
        Ok(vec![self.indices_shape.clone()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let off = self.offsets(&inputs[0].shape)?;
        if off.is_empty() {
            return Ok(Prepared::default());
        }
        let off: Vec<u32> = off.into_iter().map(|o| o as u32).collect();
        offsets_gather(ctx, "GatherElements", (inputs, outputs), &off)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let off = self.offsets(&x.shape)?;
        Ok(vec![Tensor {
            data: off.iter().map(|&o| x.data[o]).collect(),
            shape: self.indices_shape.clone(),
        }])
    }
}

// ---- The graph node: ONNX `GatherElements` ----

#[derive(Clone, Debug, PartialEq)]
pub struct GatherElementsNode {
    pub axis: i64,
}

impl GatherElementsNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<GatherElementsNode> {
        Ok(GatherElementsNode {
            axis: n.attrs.int("axis", 0),
        })
    }
}

impl GraphOp for GatherElementsNode {
    crate::node_kind!("GatherElements", host: 1);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let a = cx.axis(self.axis, x.shape.len())?;
        let ishape = cx.shape(1)?;
        if let Some(t) = cx.konst(1) {
            gather_elements_offsets(x.shape, a, &t.as_i64(), ishape).map_err(|m| cx.err(m))?;
        }
        Ok(vec![(ishape.to_vec(), x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let (Some(x), Some(idx)) = (cx.konst(0), cx.konst(1)) else {
            return Ok(None);
        };
        let a = cx.axis(self.axis, x.shape.len())?;
        let off = gather_elements_offsets(&x.shape, a, &idx.as_i64(), &idx.shape)
            .map_err(|m| cx.err(m))?;
        cx.folded(x.data.pick(&off))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let a = cx.axis(self.axis, cx.shape(0)?.len())?;
        let idx = cx.required_ints(1, "indices")?;
        let op = GatherElements {
            axis: a,
            indices: idx,
            indices_shape: cx.shape(1)?.to_vec(),
        };
        Ok(vec![Kernel::new(op, [0])])
    }
}
