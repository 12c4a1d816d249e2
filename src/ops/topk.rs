//! TopK: the k largest (or smallest) elements along one axis, sorted, and their int64 indices
//! (u32 on the GPU, like ArgMax's: `GraphOp::index_outputs`). `k` is input 1 (opset 10; an
//! attribute before), read on the host. Ties keep the lower index first; `sorted = 0` (order
//! unspecified) gets the sorted order too. The kernel (shaders/topk.wgsl) ranks each element in
//! its row; the values and the indices are one dispatch each.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::softmax::split_at_axis;
use crate::ops::{dispatch_io, expect_inputs, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, DType, Data, HostTensor, Tensor};

const WG: u32 = 256;

/// One output of TopK: the values or (`indices`) their positions along the axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TopK {
    pub axis: usize,
    pub k: usize,
    pub largest: bool,
    pub indices: bool,
}

crate::wgsl_struct! {
    pub(crate) struct TopKParams {
        n: u32,
        len: u32,
        inner: u32,
        k: u32,
    }
}

/// The selected positions of every row, in output order ((outer, k, inner) flattened), for any
/// element type with a total order on the values it holds (NaN is not ordered).
pub fn topk_positions<T: Copy + PartialOrd>(
    x: &[T],
    shape: &[usize],
    axis: usize,
    k: usize,
    largest: bool,
) -> Vec<usize> {
    let (outer, len, inner) = split_at_axis(shape, axis);
    let mut out = vec![0usize; outer * k * inner];
    let mut order: Vec<usize> = Vec::with_capacity(len);
    for o in 0..outer {
        for i in 0..inner {
            let at = |e: usize| x[(o * len + e) * inner + i];
            order.clear();
            order.extend(0..len);
            // stable: ties keep the lower index first
            order.sort_by(|&a, &b| {
                let (va, vb) = (at(a), at(b));
                let c = va.partial_cmp(&vb).unwrap_or(std::cmp::Ordering::Equal);
                if largest {
                    c.reverse()
                } else {
                    c
                }
            });
            for (r, &e) in order.iter().take(k).enumerate() {
                out[(o * k + r) * inner + i] = e;
            }
        }
    }
    out
}

impl TopK {
    fn name_str(&self) -> &'static str {
        "TopK"
    }
    fn check(&self, x: &[usize]) -> Result<Vec<usize>> {
        if self.axis >= x.len() {
            return Err(Error::invalid(
                "TopK",
                format!("axis {} of a rank-{} input", self.axis, x.len()),
            ));
        }
        if self.k > x[self.axis] {
            return Err(Error::invalid(
                "TopK",
                format!("k = {} exceeds axis {} of {x:?}", self.k, self.axis),
            ));
        }
        if numel(x) > u32::MAX as usize {
            return Err(Error::invalid("TopK", "2^32 elements or more"));
        }
        let mut out = x.to_vec();
        out[self.axis] = self.k;
        Ok(out)
    }
}

impl Op for TopK {
    fn name(&self) -> &str {
        self.name_str()
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("TopK", inputs.len(), 1, 1)?;
        Ok(vec![self.check(inputs[0])?])
    }
    fn output_dtype(&self, _i: usize) -> DType {
        if self.indices {
            DType::U32
        } else {
            DType::F32
        }
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let x = &inputs[0].shape;
        let out = self.check(x)?;
        if numel(&out) == 0 {
            return Ok(Prepared::default());
        }
        let (outer, len, inner) = split_at_axis(x, self.axis);
        // Each element is ranked against its whole row.
        crate::ops::check_row_steps(ctx, "TopK", len, len)?;
        let n = (outer * len * inner) as u32;
        let p = TopKParams {
            n,
            len: len as u32,
            inner: inner as u32,
            k: self.k as u32,
        };
        let consts = [
            ("LARGEST", self.largest as u32 as f64),
            ("IDX", self.indices as u32 as f64),
        ];
        let pipe = ctx.pipeline(&shader!("topk"), "main", &consts)?;
        dispatch_io(ctx, "TopK", &pipe, (inputs, outputs), &p, n.div_ceil(WG))
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let out = self.check(&x.shape)?;
        let (outer, len, inner) = split_at_axis(&x.shape, self.axis);
        let pos = topk_positions(&x.data, &x.shape, self.axis, self.k, self.largest);
        let data = pos
            .iter()
            .enumerate()
            .map(|(f, &e)| {
                if self.indices {
                    e as f32
                } else {
                    let (o, i) = (f / (self.k * inner), f % inner);
                    debug_assert!(o < outer);
                    x.data[(o * len + e) * inner + i]
                }
            })
            .collect();
        Ok(vec![Tensor { shape: out, data }])
    }
}

// ---- The graph node: ONNX `TopK` (Values, Indices) ----

#[derive(Clone, Debug, PartialEq)]
pub struct TopKNode {
    pub axis: i64,
    pub largest: bool,
    /// From input 1 (opset 10+) or the `k` attribute (opset 1); resolved by `infer`.
    pub k: Option<usize>,
}

impl TopKNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<TopKNode> {
        let k = if n.opset < 10 {
            Some(n.attrs.int("k", 0).max(0) as usize)
        } else {
            None
        };
        Ok(TopKNode {
            axis: n.attrs.int("axis", -1),
            largest: n.attrs.int("largest", 1) != 0,
            k,
        })
    }
}

impl GraphOp for TopKNode {
    crate::node_kind!("TopK", host: 1);
    fn max_outputs(&self) -> usize {
        2
    }
    fn index_outputs(&self) -> &'static [usize] {
        &[1]
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let a = cx.axis(self.axis, x.shape.len())?;
        self.axis = a as i64;
        if cx.has(1) {
            let k = cx.const_ints(1, "K")?.unwrap_or_default();
            let [k] = k[..] else {
                return Err(cx.err(format!("K must hold one value, got {k:?}")));
            };
            if k < 0 {
                return Err(cx.err(format!("K = {k} is negative")));
            }
            self.k = Some(k as usize);
        }
        let k = self.k.ok_or_else(|| cx.err("input 1 (K) is required"))?;
        if k > x.shape[a] {
            return Err(cx.err(format!(
                "K = {k} exceeds axis {a} of the input {:?}",
                x.shape
            )));
        }
        let mut out = x.shape.to_vec();
        out[a] = k;
        let mut outs = vec![(out.clone(), x.dtype)];
        if cx.outputs.len() > 1 {
            outs.push((out, DType::I64));
        }
        Ok(outs)
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(x) = cx.konst(0) else {
            return Ok(None);
        };
        let (a, k) = (self.axis as usize, self.k.unwrap_or(0));
        let pos = match &x.data {
            Data::F32(v) => topk_positions(v, &x.shape, a, k, self.largest),
            Data::I64(v) => topk_positions(v, &x.shape, a, k, self.largest),
        };
        let (_, len, inner) = split_at_axis(&x.shape, a);
        let src = |f: usize, e: usize| (f / (k * inner) * len + e) * inner + f % inner;
        let offsets: Vec<usize> = pos.iter().enumerate().map(|(f, &e)| src(f, e)).collect();
        let values = x.data.pick(&offsets);
        let shape = cx.out_shape(0).to_vec();
        let mut outs = vec![HostTensor {
            shape: shape.clone(),
            data: values,
        }];
        if cx.outputs.len() > 1 {
            outs.push(HostTensor::i64(
                shape,
                pos.iter().map(|&e| e as i64).collect(),
            ));
        }
        Ok(Some(outs))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = |indices| TopK {
            axis: self.axis as usize,
            k: self.k.unwrap_or(0),
            largest: self.largest,
            indices,
        };
        let mut ks = vec![Kernel::new(op(false), [0])];
        if cx.outputs.len() > 1 {
            ks.push(Kernel {
                op: Box::new(op(true)),
                inputs: vec![(0, None)],
                output: (1, None),
            });
        }
        Ok(ks)
    }
}
