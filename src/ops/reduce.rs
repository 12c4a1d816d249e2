//! The ONNX reductions over any set of axes: ReduceMean (GlobalAveragePool is ReduceMean over
//! the spatial axes), ReduceSum, ReduceSumSquare, ReduceL1, ReduceL2, ReduceMax, ReduceMin,
//! ReduceProd, ReduceLogSum and ReduceLogSumExp; one kernel (`shaders/reduce.wgsl`, the
//! reduction picked by an override constant) and one CPU twin.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::divide::{AxisMap, Division};
use crate::ops::layout::strides;
use crate::ops::softmax::rows_dispatch;
use crate::ops::{dispatch_grid, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, GpuTensor, Tensor};

const WG: u32 = 64;
use crate::ops::layout::MAX_RANK;

/// Which reduction; the discriminant is the shader's `KIND` constant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReduceKind {
    Mean = 0,
    Sum = 1,
    SumSquare = 2,
    L1 = 3,
    L2 = 4,
    Max = 5,
    Min = 6,
    Prod = 7,
    LogSum = 8,
    LogSumExp = 9,
}

impl ReduceKind {
    pub const ALL: [ReduceKind; 10] = [
        ReduceKind::Mean,
        ReduceKind::Sum,
        ReduceKind::SumSquare,
        ReduceKind::L1,
        ReduceKind::L2,
        ReduceKind::Max,
        ReduceKind::Min,
        ReduceKind::Prod,
        ReduceKind::LogSum,
        ReduceKind::LogSumExp,
    ];
    /// The ONNX op type.
    pub fn onnx_name(self) -> &'static str {
        match self {
            ReduceKind::Mean => "ReduceMean",
            ReduceKind::Sum => "ReduceSum",
            ReduceKind::SumSquare => "ReduceSumSquare",
            ReduceKind::L1 => "ReduceL1",
            ReduceKind::L2 => "ReduceL2",
            ReduceKind::Max => "ReduceMax",
            ReduceKind::Min => "ReduceMin",
            ReduceKind::Prod => "ReduceProd",
            ReduceKind::LogSum => "ReduceLogSum",
            ReduceKind::LogSumExp => "ReduceLogSumExp",
        }
    }
    pub fn from_onnx_name(op: &str) -> Option<ReduceKind> {
        ReduceKind::ALL.into_iter().find(|k| k.onnx_name() == op)
    }
    /// The reduction of `vals` (non-empty), in f64.
    pub fn apply(self, vals: impl Iterator<Item = f64> + Clone) -> f64 {
        let count = vals.clone().count() as f64;
        match self {
            ReduceKind::Mean => vals.sum::<f64>() / count,
            ReduceKind::Sum => vals.sum(),
            ReduceKind::SumSquare => vals.map(|v| v * v).sum(),
            ReduceKind::L1 => vals.map(f64::abs).sum(),
            ReduceKind::L2 => vals.map(|v| v * v).sum::<f64>().sqrt(),
            ReduceKind::Max => vals.fold(f64::NEG_INFINITY, f64::max),
            ReduceKind::Min => vals.fold(f64::INFINITY, f64::min),
            ReduceKind::Prod => vals.product(),
            ReduceKind::LogSum => vals.sum::<f64>().ln(),
            ReduceKind::LogSumExp => {
                let m = vals.clone().fold(f64::NEG_INFINITY, f64::max);
                if m.is_infinite() {
                    return m;
                }
                m + vals.map(|v| (v - m).exp()).sum::<f64>().ln()
            }
        }
    }
}

/// A reduction over a set of axes.
#[derive(Clone, Debug, PartialEq)]
pub struct Reduce {
    pub kind: ReduceKind,
    /// Normalized, distinct axes.
    pub axes: Vec<usize>,
    pub keepdims: bool,
}

impl Reduce {
    /// ReduceMean (GlobalAveragePool).
    pub fn mean(axes: Vec<usize>, keepdims: bool) -> Reduce {
        Reduce {
            kind: ReduceKind::Mean,
            axes,
            keepdims,
        }
    }
    /// (shape with reduced axes set to 1, shape with kept axes set to 1).
    fn split(&self, x: &[usize]) -> Result<(Vec<usize>, Vec<usize>)> {
        if x.len() > MAX_RANK || self.axes.iter().any(|&a| a >= x.len()) {
            return Err(Error::shape(
                self.kind.onnx_name(),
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

impl Reduce {
    /// `split` with adjacent axes of the same role (both kept or both reduced, size-1 axes
    /// either) merged into one: (kept, reduced, strides), at least one axis.
    fn merged(&self, x: &[usize]) -> Result<(Vec<usize>, Vec<usize>, Vec<usize>)> {
        let (kept, red) = self.split(x)?;
        let (mut k, mut r, mut role) = (vec![], vec![], vec![]);
        for i in 0..x.len() {
            if x[i] == 1 {
                continue;
            }
            let reduced = red[i] > 1;
            if role.last() == Some(&reduced) {
                *k.last_mut().unwrap() *= kept[i];
                *r.last_mut().unwrap() *= red[i];
            } else {
                k.push(kept[i]);
                r.push(red[i]);
                role.push(reduced);
            }
        }
        if k.is_empty() {
            k.push(1);
            r.push(1);
        }
        let full: Vec<usize> = k.iter().zip(&r).map(|(a, b)| a * b).collect();
        Ok((k, r, strides(&full).iter().map(|&s| s as usize).collect()))
    }
}

/// The most values one invocation reduces. llvmpipe (lavapipe) ends every shader invocation's
/// loops after 65,535 iterations in all, silently (measured: a mean over 2^19 values came out
/// as the sum of the first 2^18 over 2^19), so longer reductions run in passes; on other GPUs
/// the passes also spread a long row over more invocations.
const MAX_REDUCED_PER_PASS: usize = 8192;

impl Reduce {
    /// A reduction over more than [`MAX_REDUCED_PER_PASS`] values as passes: the merged view
    /// [outer, len, inner] seen as [outer, a, b, inner] (b the largest divisor of len within
    /// the bound), reduced over b into [outer, a, inner], then over a (in passes again when a
    /// is long). Each kind folds its partial results with the kind that composes. None: no
    /// such view, and the adapter runs the single pass whole (any GPU but llvmpipe).
    fn prepare_passes(
        &self,
        ctx: &Context,
        (x, y): (&GpuTensor, &GpuTensor),
        row: Option<(usize, usize, usize)>,
        shape: &[usize],
    ) -> Result<Option<Prepared>> {
        let op = self.kind.onnx_name();
        let (outer, len, inner) = row.unwrap_or((0, 0, 0));
        let b = (2..=MAX_REDUCED_PER_PASS).rev().find(|b| len % b == 0);
        let (Some(b), Some(_)) = (b, row) else {
            if !ctx.is_cpu() {
                return Ok(None);
            }
            return Err(Error::invalid(
                op,
                format!(
                    "a reduction over {len} values (axes {:?} of {:?}) on llvmpipe, which ends \
                     shader loops after 65,535 iterations, runs in passes of at most \
                     {MAX_REDUCED_PER_PASS} values: it needs one reduced run whose length has \
                     such a divisor",
                    self.axes, shape
                ),
            ));
        };
        let a = len / b;
        let (first, then) = match self.kind {
            ReduceKind::SumSquare | ReduceKind::L1 => (self.kind, ReduceKind::Sum),
            ReduceKind::LogSum => (ReduceKind::Sum, ReduceKind::LogSum),
            // Mean of equal-size means; sqrt of the sum of squared L2s; the rest fold alike.
            k => (k, k),
        };
        let partial = ctx.empty(&[outer, a, inner], x.dtype)?;
        let pass = |kind, axis| Reduce {
            kind,
            axes: vec![axis],
            keepdims: false,
        };
        let x4 = x.reshaped(vec![outer, a, b, inner])?;
        let mut p = pass(first, 2).prepare(ctx, &[&x4], &[&partial])?;
        let y2 = y.reshaped(vec![outer, inner])?;
        let q = pass(then, 1).prepare(ctx, &[&partial], &[&y2])?;
        p.dispatches.extend(q.dispatches);
        p.keep.extend(q.keep);
        p.keep.push(partial);
        Ok(Some(p))
    }

    /// reduce.wgsl's vec4 entries where the merged view is [outer, len, inner] with len
    /// reduced and whole vec4s along a row (inner == 1) or across rows (inner % 4 == 0).
    fn vec4_dispatch(
        &self,
        ctx: &Context,
        (x, y): (&GpuTensor, &GpuTensor),
        (outer, len, inner): (usize, usize, usize),
    ) -> Result<Option<Prepared>> {
        if self.kind == ReduceKind::LogSumExp {
            return Ok(None);
        }
        let (entry, layout) = if inner % 4 == 0 {
            ("main_cols4", (outer, len, inner / 4))
        } else if inner == 1 && len % 4 == 0 {
            ("main_row4", (outer, len, 1))
        } else {
            return Ok(None);
        };
        let pipe = ctx.pipeline(
            &shader!("reduce"),
            entry,
            &[("KIND", self.kind as u32 as f64)],
        )?;
        rows_dispatch(ctx, self.kind.onnx_name(), &pipe, [x, y], layout).map(Some)
    }
}

crate::wgsl_struct! {
    pub(crate) struct ReduceParams {
        n: u32, rank: u32, count: u32, _pad: u32,
        out_shape: [u32; MAX_RANK], red_shape: [u32; MAX_RANK],
        strides: [u32; MAX_RANK],
    }
}

impl Op for Reduce {
    fn name(&self) -> &str {
        self.kind.onnx_name()
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let op = self.kind.onnx_name();
        crate::ops::expect_inputs(op, inputs.len(), 1, 1)?;
        let x = inputs[0];
        let (kept, red) = self.split(x)?;
        if numel(&red) == 0 || numel(x) == 0 {
            return Err(Error::shape(
                op,
                "input",
                "no zero-sized dimension",
                format!("{x:?}"),
            ));
        }
        if numel(x) > u32::MAX as usize {
            return Err(Error::shape(
                op,
                "input",
                "fewer than 2^32 elements",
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
        self.output_shapes(&[x])?;
        let (kept, red, st) = self.merged(x)?;
        // [outer, len, inner] when one run of axes is reduced.
        let reduced: Vec<usize> = (0..red.len()).filter(|&k| red[k] > 1).collect();
        let row = match reduced[..] {
            [d] => Some((numel(&kept[..d]), red[d], numel(&kept[d + 1..]))),
            _ => None,
        };
        let io = (inputs[0], outputs[0]);
        if numel(&red) > MAX_REDUCED_PER_PASS {
            if let Some(p) = self.prepare_passes(ctx, io, row, x)? {
                return Ok(p);
            }
        }
        if let Some(d) = row
            .map(|r| self.vec4_dispatch(ctx, io, r))
            .transpose()?
            .flatten()
        {
            return Ok(d);
        }
        let mut p = ReduceParams {
            n: numel(&kept) as u32,
            rank: kept.len() as u32,
            count: numel(&red) as u32,
            _pad: 0,
            out_shape: [1; MAX_RANK],
            red_shape: [1; MAX_RANK],
            strides: [0; MAX_RANK],
        };
        for k in 0..kept.len() {
            p.out_shape[k] = kept[k] as u32;
            p.red_shape[k] = red[k] as u32;
            p.strides[k] = st[k] as u32;
        }
        let pipe = ctx.pipeline(
            &shader!("reduce"),
            "main",
            &[("KIND", self.kind as u32 as f64)],
        )?;
        dispatch_grid(
            ctx,
            self.kind.onnx_name(),
            &pipe,
            &[inputs[0], outputs[0]],
            &p,
            p.n.div_ceil(WG),
        )
        .map(Prepared::one)
    }
    /// The kept axes divide (a squeeze-excite mean over a large map: its channels); each piece
    /// reduces its own rows whole.
    fn divide(&self, inputs: &[&[usize]]) -> Option<Division> {
        let x = inputs.first()?;
        let mut out_axis = 0;
        let map: Vec<AxisMap> = (0..x.len())
            .map(|i| match (self.axes.contains(&i), self.keepdims) {
                (true, true) => {
                    out_axis += 1;
                    AxisMap::Full
                }
                (true, false) => AxisMap::Full,
                (false, _) => {
                    out_axis += 1;
                    AxisMap::Follow(out_axis - 1)
                }
            })
            .collect();
        Some(Division {
            axis: out_axis.checked_sub(1)?,
            granule: 1,
            inputs: vec![map],
            part: None,
            unbounded: Vec::new(),
            flat: false,
        })
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let out = self.output_shapes(&[&x.shape])?.remove(0);
        let data = reduce_f64(self, &x.shape, |i| x.data[i] as f64)?
            .into_iter()
            .map(|v| v as f32)
            .collect();
        Ok(vec![Tensor { shape: out, data }])
    }
}

/// The reduction of the tensor of `shape` whose element at flat index i is `at(i)`, in f64,
/// one value per kept position (row-major).
fn reduce_f64(op: &Reduce, shape: &[usize], at: impl Fn(usize) -> f64) -> Result<Vec<f64>> {
    let (kept, red) = op.split(shape)?;
    let st = strides(shape);
    let count = numel(&red);
    let mut data = Vec::with_capacity(numel(&kept));
    for i in 0..numel(&kept) {
        let (mut rem, mut base) = (i, 0usize);
        for k in (0..kept.len()).rev() {
            base += (rem % kept[k]) * st[k] as usize;
            rem /= kept[k];
        }
        let offsets = (0..count).map(|r| {
            let (mut q, mut off) = (r, base);
            for k in (0..red.len()).rev() {
                off += (q % red[k]) * st[k] as usize;
                q /= red[k];
            }
            off
        });
        data.push(op.kind.apply(offsets.map(&at)));
    }
    Ok(data)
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

// ---- The graph node: ONNX `Reduce*` (axes from the attribute or, since opset 18 (ReduceSum:
// 13), input 1; `noop_with_empty_axes` with the input form) ----

use crate::ops::elementwise::Unary;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::{DType, Data, HostTensor};

#[derive(Clone, Debug, PartialEq)]
pub struct ReduceNode {
    pub kind: ReduceKind,
    /// After `infer`: the normalized axes to reduce (empty: a copy).
    pub axes: Option<Vec<i64>>,
    pub keepdims: bool,
    pub noop_with_empty_axes: bool,
    /// After `infer`: the input has no elements, so the result (the reduction's identity:
    /// 0, 1, -inf, +inf) follows from the shapes alone.
    pub empty_input: bool,
}

impl ReduceNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<ReduceNode> {
        let kind = ReduceKind::from_onnx_name(n.op_type)
            .ok_or_else(|| format!("{} is not a reduction", n.op_type))?;
        let keepdims = n.attrs.int("keepdims", 1);
        if keepdims != 0 && keepdims != 1 {
            return Err(format!("keepdims must be 0 or 1, not {keepdims}"));
        }
        let noop = n.attrs.int("noop_with_empty_axes", 0);
        if noop != 0 && noop != 1 {
            return Err(format!("noop_with_empty_axes must be 0 or 1, not {noop}"));
        }
        Ok(ReduceNode {
            kind,
            axes: n.attrs.ints("axes"),
            keepdims: keepdims != 0,
            noop_with_empty_axes: noop != 0,
            empty_input: false,
        })
    }
    fn op(&self, rank: usize) -> Reduce {
        Reduce {
            kind: self.kind,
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

impl GraphOp for ReduceNode {
    fn host_inputs(&self) -> &'static [usize] {
        &[1]
    }
    fn kind(&self) -> &'static str {
        self.kind.onnx_name()
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let shape = x.shape;
        if let Some(v) = cx.const_ints(1, "axes")? {
            self.axes = Some(v);
        }
        let ax = match self.axes.as_deref() {
            Some(a) if !a.is_empty() => cx.axes(a, shape.len())?,
            _ if self.noop_with_empty_axes => vec![],
            _ => (0..shape.len()).collect(),
        };
        self.axes = Some(ax.iter().map(|&a| a as i64).collect());
        self.noop_with_empty_axes = false;
        self.empty_input = numel(shape) == 0;
        let out = if self.keepdims {
            (0..shape.len())
                .map(|i| if ax.contains(&i) { 1 } else { shape[i] })
                .collect()
        } else {
            (0..shape.len())
                .filter(|i| !ax.contains(i))
                .map(|i| shape[i])
                .collect()
        };
        // Integer tensors (constants) reduce to integers, as ONNX's `T` says.
        let dtype = if x.dtype == DType::I64 {
            DType::I64
        } else {
            DType::F32
        };
        Ok(vec![(out, dtype)])
    }
    fn folds_from_shapes(&self) -> bool {
        self.empty_input
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let shape = cx.out_shape(0).to_vec();
        let err = |e: Error| cx.err(e.to_string());
        let Some(x) = cx.konst(0) else {
            if !self.empty_input {
                return Ok(None);
            }
            // No elements: every output is the reduction of the empty set.
            let op = self.op(cx.shape(0)?.len());
            let r = reduce_f64(&op, cx.shape(0)?, |_| 0.0).map_err(err)?;
            return Ok(Some(vec![match cx.out_dtype(0) {
                DType::I64 => HostTensor::i64(shape, r.into_iter().map(|v| v as i64).collect()),
                _ => HostTensor::f32(shape, r.into_iter().map(|v| v as f32).collect()),
            }]));
        };
        let op = self.op(x.shape.len());
        if op.axes.is_empty() {
            return Ok(Some(vec![HostTensor {
                shape,
                data: x.data.clone(),
            }]));
        }
        let t = match &x.data {
            Data::I64(v) => {
                let r = reduce_f64(&op, &x.shape, |i| v[i] as f64).map_err(err)?;
                HostTensor::i64(shape, r.into_iter().map(|v| v as i64).collect())
            }
            Data::F32(v) => {
                let r = reduce_f64(&op, &x.shape, |i| v[i] as f64).map_err(err)?;
                HostTensor::f32(shape, r.into_iter().map(|v| v as f32).collect())
            }
        };
        Ok(Some(vec![t]))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = self.op(cx.shape(0)?.len());
        if op.axes.is_empty() {
            return Ok(vec![Kernel::new(Unary::Identity, [0])]);
        }
        Ok(vec![Kernel::new(op, [0])])
    }
}
