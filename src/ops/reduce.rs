//! ReduceMean over any set of axes (GlobalAveragePool is ReduceMean over the spatial axes).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::layout::strides;
use crate::ops::{dispatch_grid, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, Tensor};

const WG: u32 = 64;
const MAX_RANK: usize = 8;

#[derive(Clone, Debug, PartialEq)]
pub struct ReduceMean {
    /// Normalized, distinct axes.
    pub axes: Vec<usize>,
    pub keepdims: bool,
}

impl ReduceMean {
    /// (shape with reduced axes set to 1, shape with kept axes set to 1).
    fn split(&self, x: &[usize]) -> Result<(Vec<usize>, Vec<usize>)> {
        if x.len() > MAX_RANK || self.axes.iter().any(|&a| a >= x.len()) {
            return Err(Error::shape(
                "ReduceMean",
                "input",
                format!("rank <= {MAX_RANK} covering axes {:?}", self.axes),
                format!("{x:?}"),
            ));
        }
        let kept = (0..x.len())
            .map(|i| if self.axes.contains(&i) { 1 } else { x[i] })
            .collect();
        let red = (0..x.len())
            .map(|i| if self.axes.contains(&i) { x[i] } else { 1 })
            .collect();
        Ok((kept, red))
    }
}

crate::wgsl_struct! {
    pub(crate) struct ReduceParams {
        n: u32,
        rank: u32,
        count: u32,
        _pad: u32,
        out_shape: [u32; MAX_RANK],
        red_shape: [u32; MAX_RANK],
        strides: [u32; MAX_RANK],
    }
}

impl Op for ReduceMean {
    fn name(&self) -> &str {
        "ReduceMean"
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        crate::ops::expect_inputs("ReduceMean", inputs.len(), 1, 1)?;
        let x = inputs[0];
        let (kept, red) = self.split(x)?;
        if numel(&red) == 0 {
            return Err(Error::shape(
                "ReduceMean",
                "input",
                "non-empty reduced axes",
                format!("{x:?}"),
            ));
        }
        Ok(vec![if self.keepdims {
            kept
        } else {
            (0..x.len())
                .filter(|i| !self.axes.contains(i))
                .map(|i| x[i])
                .collect()
        }])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let x = &inputs[0].shape;
        let (kept, red) = self.split(x)?;
        let st = strides(x);
        let mut p = ReduceParams {
            n: numel(&kept) as u32,
            rank: x.len().max(1) as u32,
            count: numel(&red) as u32,
            _pad: 0,
            out_shape: [1; MAX_RANK],
            red_shape: [1; MAX_RANK],
            strides: [0; MAX_RANK],
        };
        for k in 0..x.len() {
            p.out_shape[k] = kept[k] as u32;
            p.red_shape[k] = red[k] as u32;
            p.strides[k] = st[k] as u32;
        }
        let pipe = ctx.pipeline(&shader!("reduce"), "main", &[])?;
        dispatch_grid(
            ctx,
            "ReduceMean",
            &pipe,
            &[inputs[0], outputs[0]],
            &p,
            p.n.div_ceil(WG),
        )
        .map(Prepared::one)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let out = self.output_shapes(&[&x.shape])?.remove(0);
        let (kept, red) = self.split(&x.shape)?;
        let st = strides(&x.shape);
        let count = numel(&red);
        let mut data = Vec::with_capacity(numel(&kept));
        for i in 0..numel(&kept) {
            let (mut rem, mut base) = (i, 0usize);
            for k in (0..kept.len()).rev() {
                base += (rem % kept[k]) * st[k] as usize;
                rem /= kept[k];
            }
            let mut acc = 0f64;
            for r in 0..count {
                let (mut q, mut off) = (r, base);
                for k in (0..red.len()).rev() {
                    off += (q % red[k]) * st[k] as usize;
                    q /= red[k];
                }
                acc += x.data[off] as f64;
            }
            data.push((acc / count as f64) as f32);
        }
        Ok(vec![Tensor { shape: out, data }])
    }
}

/// Row statistics over the dims from `axis` on: LayerNormalization's Mean and InvStdDev outputs
/// (shape: the input's with dims from `axis` set to 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowStats {
    pub axis: usize,
    pub inv_std: bool,
    pub epsilon: f32,
}

crate::wgsl_struct! {
    pub(crate) struct StatsParams {
        rows: u32,
        len: u32,
        eps: f32,
        _pad: u32,
    }
}

impl RowStats {
    fn rows_len(&self, x: &[usize]) -> Result<(usize, usize)> {
        if self.axis >= x.len() {
            return Err(Error::shape(
                "LayerNormalization stats",
                "input",
                format!("rank > {}", self.axis),
                format!("{x:?}"),
            ));
        }
        Ok((numel(&x[..self.axis]), numel(&x[self.axis..])))
    }
}

impl Op for RowStats {
    fn name(&self) -> &str {
        if self.inv_std {
            "InvStdDev"
        } else {
            "Mean"
        }
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        crate::ops::expect_inputs(self.name(), inputs.len(), 1, 1)?;
        let x = inputs[0];
        self.rows_len(x)?;
        Ok(vec![(0..x.len())
            .map(|i| if i < self.axis { x[i] } else { 1 })
            .collect()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let (rows, len) = self.rows_len(&inputs[0].shape)?;
        let p = StatsParams {
            rows: rows as u32,
            len: len as u32,
            eps: self.epsilon,
            _pad: 0,
        };
        let pipe = ctx.pipeline(
            &shader!("row_stats"),
            "main",
            &[("INV_STD", self.inv_std as u32 as f64)],
        )?;
        let (x, y, groups) = (inputs[0], outputs[0], (rows as u32).div_ceil(WG));
        dispatch_grid(ctx, self.name(), &pipe, &[x, y], &p, groups).map(Prepared::one)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let (rows, len) = self.rows_len(&x.shape)?;
        let out = self.output_shapes(&[&x.shape])?.remove(0);
        let data = (0..rows)
            .map(|r| {
                let row = &x.data[r * len..(r + 1) * len];
                let mean = row.iter().map(|&v| v as f64).sum::<f64>() / len as f64;
                if !self.inv_std {
                    return mean as f32;
                }
                let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / len as f64;
                (1.0 / (var + self.epsilon as f64).sqrt()) as f32
            })
            .collect();
        Ok(vec![Tensor { shape: out, data }])
    }
}

// ---- The graph node: ONNX `ReduceMean` (axes from the attribute or, since opset 18, input 1) ----

use crate::ops::elementwise::Unary;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::{DType, HostTensor};

#[derive(Clone, Debug, PartialEq)]
pub struct ReduceMeanNode {
    /// After `infer`: the normalized axes to reduce (empty: a copy).
    pub axes: Option<Vec<i64>>,
    pub keepdims: bool,
    pub noop_with_empty_axes: bool,
}

impl ReduceMeanNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<ReduceMeanNode> {
        Ok(ReduceMeanNode {
            axes: n.attrs.ints("axes"),
            keepdims: n.attrs.int("keepdims", 1) != 0,
            noop_with_empty_axes: n.flag("noop_with_empty_axes"),
        })
    }
    fn op(&self, rank: usize) -> ReduceMean {
        ReduceMean {
            axes: self
                .axes
                .clone()
                .unwrap_or_else(|| (0..rank as i64).collect())
                .iter()
                .map(|&a| a as usize)
                .collect(),
            keepdims: self.keepdims,
        }
    }
}

impl GraphOp for ReduceMeanNode {
    fn kind(&self) -> &'static str {
        "ReduceMean"
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        if let Some(v) = cx.const_ints(1, "axes")? {
            self.axes = Some(v);
        }
        let ax = match self.axes.as_deref() {
            Some(a) if !a.is_empty() => cx.axes(a, x.len())?,
            _ if self.noop_with_empty_axes => vec![],
            _ => (0..x.len()).collect(),
        };
        self.axes = Some(ax.iter().map(|&a| a as i64).collect());
        self.noop_with_empty_axes = false;
        let out = if self.keepdims {
            (0..x.len())
                .map(|i| if ax.contains(&i) { 1 } else { x[i] })
                .collect()
        } else {
            (0..x.len())
                .filter(|i| !ax.contains(i))
                .map(|i| x[i])
                .collect()
        };
        Ok(vec![(out, DType::F32)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(x) = cx.konst(0) else {
            return Ok(None);
        };
        let t = x.to_tensor();
        let r = self.op(t.shape.len()).cpu(&[&t])?.remove(0);
        Ok(Some(vec![HostTensor::f32(
            cx.out_shape(0).to_vec(),
            r.data,
        )]))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = self.op(cx.shape(0)?.len());
        if op.axes.is_empty() {
            return Ok(vec![Kernel::new(Unary::Identity, [0])]);
        }
        Ok(vec![Kernel::new(op, [0])])
    }
}
