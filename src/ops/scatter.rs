//! ScatterND and ScatterElements, reductions none / add / mul / max / min (opset 16/18). The indices (input 1) are read on the
//! host, which resolves each update element to the output element it lands on; on the GPU
//! (shaders/scatter.wgsl) every output element folds its own updates in order, so duplicate
//! indices give the same result as the sequential reference.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::layout::{step_index, strides};
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::{dispatch_grid, expect_inputs, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, Data, HostTensor, Tensor};

const WG: u32 = 256;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reduction {
    None,
    Add,
    Mul,
    Max,
    Min,
}

impl Reduction {
    fn apply<T: Copy + PartialOrd + std::ops::Add<Output = T> + std::ops::Mul<Output = T>>(
        self,
        v: T,
        u: T,
    ) -> T {
        match self {
            Reduction::None => u,
            Reduction::Add => v + u,
            Reduction::Mul => v * u,
            Reduction::Max => {
                if u > v {
                    u
                } else {
                    v
                }
            }
            Reduction::Min => {
                if u < v {
                    u
                } else {
                    v
                }
            }
        }
    }
}

/// Which scatter: ND (indices' last dim addresses a slice of data) or along an axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScatterKind {
    Nd,
    Elements { axis: usize },
}

/// The output element each update element lands on (update elements in row-major order), for
/// data of shape `x`, indices (values, shape) and updates of shape `u`; `Err`: the message.
pub fn scatter_targets(
    kind: ScatterKind,
    x: &[usize],
    indices: &[i64],
    ishape: &[usize],
    u: &[usize],
) -> std::result::Result<Vec<usize>, String> {
    let st = strides(x);
    let norm = |j: i64, d: usize| -> std::result::Result<usize, String> {
        let j2 = if j < 0 { j + d as i64 } else { j };
        if (0..d as i64).contains(&j2) {
            Ok(j2 as usize)
        } else {
            Err(format!("index {j} is out of range for a dim of size {d}"))
        }
    };
    match kind {
        ScatterKind::Nd => {
            let Some((&q, batch)) = ishape.split_last() else {
                return Err("indices must have rank 1 or more".into());
            };
            if q > x.len() {
                return Err(format!(
                    "indices' last dim {q} exceeds the rank of data {x:?}"
                ));
            }
            let mut want = batch.to_vec();
            want.extend(&x[q..]);
            if u != want.as_slice() {
                return Err(format!(
                    "updates {u:?} must have shape {want:?} (indices {ishape:?}, data {x:?})"
                ));
            }
            let slice = numel(&x[q..]);
            let mut out = Vec::with_capacity(numel(u));
            if indices.len() != numel(ishape) {
                return Err(format!("{} indices for shape {ishape:?}", indices.len()));
            }
            for tuple in (0..numel(batch)).map(|b| &indices[b * q..(b + 1) * q]) {
                let mut base = 0;
                for (k, &j) in tuple.iter().enumerate() {
                    base += norm(j, x[k])? * st[k] as usize;
                }
                out.extend(base..base + slice);
            }
            Ok(out)
        }
        ScatterKind::Elements { axis } => {
            if ishape != u || ishape.len() != x.len() || axis >= x.len() {
                return Err(format!(
                    "indices {ishape:?} and updates {u:?} must have one shape of the rank of data {x:?}"
                ));
            }
            if let Some(k) = (0..x.len()).find(|&k| k != axis && ishape[k] > x[k]) {
                return Err(format!(
                    "indices {ishape:?} exceed data {x:?} along axis {k}"
                ));
            }
            let r = x.len();
            let mut idx = vec![0usize; r];
            let mut out = Vec::with_capacity(indices.len());
            for &j in indices {
                let mut s = 0;
                for k in 0..r {
                    let c = if k == axis { norm(j, x[axis])? } else { idx[k] };
                    s += c * st[k] as usize;
                }
                out.push(s);
                step_index(&mut idx, ishape);
            }
            Ok(out)
        }
    }
}

/// The sequential reference: data, then every update folded into its target in order.
pub fn scatter_apply<T>(red: Reduction, data: &[T], updates: &[T], targets: &[usize]) -> Vec<T>
where
    T: Copy + PartialOrd + std::ops::Add<Output = T> + std::ops::Mul<Output = T>,
{
    let mut out = data.to_vec();
    for (&t, &u) in targets.iter().zip(updates) {
        out[t] = red.apply(out[t], u);
    }
    out
}

/// The kernel: inputs data and updates; the indices already resolved to targets.
#[derive(Clone, Debug, PartialEq)]
pub struct Scatter {
    pub name: &'static str,
    pub reduction: Reduction,
    /// The output element of each update element.
    pub targets: Vec<usize>,
}

crate::wgsl_struct! {
    pub(crate) struct ScatterParams {
        n: u32,
        _p: [u32; 3],
    }
}

impl Scatter {
    fn check(&self, x: &[usize], u: &[usize]) -> Result<()> {
        let n = numel(x);
        if numel(u) != self.targets.len() || self.targets.iter().any(|&t| t >= n) {
            return Err(Error::invalid(
                self.name,
                format!(
                    "{} targets for updates {u:?} into data {x:?}",
                    self.targets.len()
                ),
            ));
        }
        Ok(())
    }
}

impl Op for Scatter {
    fn name(&self) -> &str {
        self.name
    }
    /// Inputs: data, updates.
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs(self.name, inputs.len(), 2, 2)?;
        self.check(inputs[0], inputs[1])?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        self.check(&inputs[0].shape, &inputs[1].shape)?;
        let n = inputs[0].numel();
        if n == 0 {
            return Ok(Prepared::default());
        }
        // CSR by target, stable: counts, prefix sums, then the update positions in order.
        let mut first = vec![0u32; n + 1];
        for &t in &self.targets {
            first[t + 1] += 1;
        }
        for i in 0..n {
            first[i + 1] += first[i];
        }
        let mut fill = first.clone();
        let mut list = vec![0u32; self.targets.len().max(1)];
        for (j, &t) in self.targets.iter().enumerate() {
            list[fill[t] as usize] = j as u32;
            fill[t] += 1;
        }
        let first_t = ctx.upload_u32(&[n + 1], &first)?;
        let list_t = ctx.upload_u32(&[list.len()], &list)?;
        let red = match self.reduction {
            Reduction::None => 0,
            Reduction::Add => 1,
            Reduction::Mul => 2,
            Reduction::Max => 3,
            Reduction::Min => 4,
        };
        let pipe = ctx.pipeline(&shader!("scatter"), "main", &[("REDUCTION", red as f64)])?;
        let p = ScatterParams {
            n: n as u32,
            _p: [0; 3],
        };
        let bufs = [inputs[0], inputs[1], &first_t, &list_t, outputs[0]];
        let d = dispatch_grid(ctx, self.name, &pipe, &bufs, &p, (n as u32).div_ceil(WG))?;
        Ok(Prepared::keeping(d, vec![first_t, list_t]))
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (x, u) = (inputs[0], inputs[1]);
        self.check(&x.shape, &u.shape)?;
        Ok(vec![Tensor {
            data: scatter_apply(self.reduction, &x.data, &u.data, &self.targets),
            shape: x.shape.clone(),
        }])
    }
}

// ---- The graph node: ONNX `ScatterND`, `ScatterElements` ----

#[derive(Clone, Debug, PartialEq)]
pub struct ScatterNode {
    pub nd: bool,
    pub axis: i64,
    pub reduction: Reduction,
}

/// The `reduction` attribute's values.
const REDUCTIONS: &[(&str, Reduction)] = &[
    ("none", Reduction::None),
    ("add", Reduction::Add),
    ("mul", Reduction::Mul),
    ("max", Reduction::Max),
    ("min", Reduction::Min),
];

impl ScatterNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<ScatterNode> {
        let reduction = n.choice("reduction", "none", REDUCTIONS)?;
        Ok(ScatterNode {
            nd: n.op_type == "ScatterND",
            axis: n.attrs.int("axis", 0),
            reduction,
        })
    }
    fn name(&self) -> &'static str {
        if self.nd {
            "ScatterND"
        } else {
            "ScatterElements"
        }
    }
    fn targets(&self, cx: &NodeCx) -> Result<Vec<usize>> {
        let x = cx.shape(0)?;
        let kind = if self.nd {
            ScatterKind::Nd
        } else {
            ScatterKind::Elements {
                axis: cx.axis(self.axis, x.len())?,
            }
        };
        let idx = cx.required_ints(1, "indices")?;
        scatter_targets(kind, x, &idx, cx.shape(1)?, cx.shape(2)?).map_err(|m| cx.err(m))
    }
}

impl GraphOp for ScatterNode {
    fn kind(&self) -> &'static str {
        self.name()
    }
    fn host_inputs(&self) -> &'static [usize] {
        &[1]
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        if cx.is_const(1) {
            self.targets(cx)?;
        }
        Ok(vec![(x.shape.to_vec(), x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let (Some(x), Some(u)) = (cx.konst(0), cx.konst(2)) else {
            return Ok(None);
        };
        let t = self.targets(cx)?;
        let data = match (&x.data, &u.data) {
            (Data::I64(d), Data::I64(v)) => Data::I64(scatter_apply(self.reduction, d, v, &t)),
            _ => Data::F32(scatter_apply(self.reduction, &x.as_f32(), &u.as_f32(), &t)),
        };
        cx.folded(data)
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = Scatter {
            name: self.name(),
            reduction: self.reduction,
            targets: self.targets(cx)?,
        };
        Ok(vec![Kernel::new(op, [0, 2])])
    }
}
