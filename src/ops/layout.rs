//! Data movement: Transpose, Slice, Expand, Split and Concat (any axis) as strided copies, and
//! Gather with constant indices. The strided-copy plan (`Strided`) is shared by the GPU path,
//! the CPU twins and constant folding (which runs it on int64 data too).

use crate::error::{Error, Result};
use crate::gpu::{Context, Pipeline};
use crate::ops::elementwise::{merge_axes, vec4_run};
use crate::ops::{dispatch_grid, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, DType, GpuTensor, Tensor};
use std::sync::Arc;

const WG: u32 = 256;
/// Highest rank the strided-copy shader takes.
pub const MAX_RANK: usize = 8;

/// Row-major element strides of a shape.
pub fn strides(shape: &[usize]) -> Vec<i64> {
    let mut s = vec![1i64; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1] as i64;
    }
    s
}

/// `vals` in a uniform's `MAX_RANK` slots (one per axis), `fill` in the slots after them.
pub fn ranked<T: Copy>(vals: impl IntoIterator<Item = T>, fill: T) -> [T; MAX_RANK] {
    let mut out = [fill; MAX_RANK];
    for (o, v) in out.iter_mut().zip(vals) {
        *o = v;
    }
    out
}

/// Steps the row-major multi-index `idx` over `shape` to the next element (past the last: all
/// zero again).
pub fn step_index(idx: &mut [usize], shape: &[usize]) {
    for k in (0..idx.len()).rev() {
        idx[k] += 1;
        if idx[k] < shape[k] {
            return;
        }
        idx[k] = 0;
    }
}

/// The one dispatch of the gathers by host indices (Gather, GatherElements): `idx` uploaded (one
/// 0 when empty) and bound between `inputs[0]` and `outputs[0]`, kept by the plan.
pub(crate) fn index_dispatch<P: bytemuck::Pod>(
    ctx: &Context,
    label: &str,
    pipeline: &Arc<Pipeline>,
    (inputs, outputs): (&Tensors, &Tensors),
    idx: &[u32],
    params: &P,
    groups: u32,
) -> Result<Prepared> {
    let idx_t = ctx.upload_u32(&[idx.len().max(1)], if idx.is_empty() { &[0] } else { idx })?;
    let bufs = [inputs[0], &idx_t, outputs[0]];
    let d = dispatch_grid(ctx, label, pipeline, &bufs, params, groups)?;
    Ok(Prepared::keeping(d, vec![idx_t]))
}

/// A gather of single elements by host-resolved offsets (GatherElements): `outputs[0][i]` =
/// `inputs[0][offsets[i]]`, through the Gather kernel viewing the source as one axis.
pub(crate) fn offsets_gather(
    ctx: &Context,
    label: &str,
    io: (&Tensors, &Tensors),
    offsets: &[u32],
) -> Result<Prepared> {
    let n = offsets.len() as u32;
    let p = GatherParams {
        n,
        k: n,
        axis_dim: io.0[0].numel() as u32,
        inner: 1,
    };
    let pipe = ctx.pipeline(&shader!("gather"), "main", &[])?;
    index_dispatch(ctx, label, &pipe, io, offsets, &p, n.div_ceil(WG))
}

/// A strided read of a source tensor: element `i` (multi-index over `shape`) comes from
/// `base + sum(i_k * strides[k])`.
#[derive(Clone, Debug, PartialEq)]
pub struct Strided {
    pub shape: Vec<usize>,
    pub base: i64,
    pub strides: Vec<i64>,
}

impl Strided {
    pub fn transpose(shape: &[usize], perm: &[usize]) -> Strided {
        let st = strides(shape);
        Strided {
            shape: perm.iter().map(|&p| shape[p]).collect(),
            base: 0,
            strides: perm.iter().map(|&p| st[p]).collect(),
        }
    }
    /// `starts`/`steps` normalized per dimension (see shapes.rs), `out` the sliced shape.
    pub fn slice(shape: &[usize], starts: &[i64], steps: &[i64], out: &[usize]) -> Strided {
        let st = strides(shape);
        Strided {
            shape: out.to_vec(),
            base: (0..shape.len()).map(|k| starts[k] * st[k]).sum(),
            strides: (0..shape.len()).map(|k| steps[k] * st[k]).collect(),
        }
    }
    /// Numpy broadcast of `shape` to `out` (stride 0 on broadcast dims).
    pub fn broadcast(shape: &[usize], out: &[usize]) -> Strided {
        let st = strides(shape);
        let r = out.len();
        let mut s = vec![0i64; r];
        for i in 0..shape.len() {
            let o = i + r - shape.len();
            s[o] = if shape[i] == 1 { 0 } else { st[i] };
        }
        Strided {
            shape: out.to_vec(),
            base: 0,
            strides: s,
        }
    }
    /// Source offsets of the first `n` output elements.
    pub fn offsets(&self, n: usize) -> Vec<usize> {
        let mut out = Vec::with_capacity(n);
        let r = self.shape.len();
        let mut idx = vec![0usize; r];
        let mut off = self.base;
        for _ in 0..n {
            out.push(off as usize);
            for k in (0..r).rev() {
                idx[k] += 1;
                off += self.strides[k];
                if idx[k] < self.shape[k] {
                    break;
                }
                off -= self.strides[k] * self.shape[k] as i64;
                idx[k] = 0;
            }
        }
        out
    }
    pub fn apply<T: Copy>(&self, src: &[T]) -> Vec<T> {
        self.offsets(numel(&self.shape))
            .into_iter()
            .map(|o| src[o])
            .collect()
    }
}

/// Concatenation along `axis` of (data, shape) parts on the CPU.
pub fn concat_cpu<T: Copy>(parts: &[(&[T], &[usize])], axis: usize) -> Vec<T> {
    let Some((_, s0)) = parts.first() else {
        return Vec::new();
    };
    let outer: usize = s0[..axis].iter().product();
    let mut out = Vec::new();
    for o in 0..outer {
        for (d, s) in parts {
            let chunk: usize = s[axis..].iter().product();
            out.extend_from_slice(&d[o * chunk..(o + 1) * chunk]);
        }
    }
    out
}

/// Gather along `axis` with normalized (non-negative, in-range) indices on the CPU.
pub fn gather_cpu<T: Copy>(data: &[T], shape: &[usize], axis: usize, idx: &[i64]) -> Vec<T> {
    let outer: usize = shape[..axis].iter().product();
    let inner: usize = shape[axis + 1..].iter().product();
    let d = shape[axis];
    let mut out = Vec::with_capacity(outer * idx.len() * inner);
    for o in 0..outer {
        for &j in idx {
            let b = (o * d + j as usize) * inner;
            out.extend_from_slice(&data[b..b + inner]);
        }
    }
    out
}

crate::wgsl_struct! {
    pub(crate) struct CopyParams {
        n: u32, rank: u32, src_base: i32, dst_base: i32,
        shape: [u32; MAX_RANK],
        src_strides: [i32; MAX_RANK], dst_strides: [i32; MAX_RANK],
    }
}

/// Rejects shapes of more than `MAX_RANK` axes (the kernels' uniforms hold `MAX_RANK` slots).
pub fn check_rank(op: &str, tensor: &str, shape: &[usize]) -> Result<()> {
    if shape.len() > MAX_RANK {
        return Err(Error::shape(
            op,
            tensor,
            format!("rank <= {MAX_RANK}"),
            format!("{shape:?}"),
        ));
    }
    Ok(())
}

/// One strided-copy dispatch: `src` read through `read`, written to `dst` at `dst_base` with
/// `dst_strides` (row-major over `read.shape` for a plain copy).
fn copy_dispatch(
    ctx: &Context,
    label: &str,
    src: &GpuTensor,
    dst: &GpuTensor,
    read: &Strided,
    dst_base: i64,
    dst_strides: &[i64],
) -> Result<crate::gpu::Dispatch> {
    check_rank(label, "input", &read.shape)?;
    if let Some(d) = transpose4_dispatch(ctx, label, src, dst, read, dst_base, dst_strides)? {
        return Ok(d);
    }
    let n = numel(&read.shape);
    // Axes both sides step through as one are merged: fewer divisions per run.
    let (shape, [ss, ds]) = merge_axes(&read.shape, [read.strides.clone(), dst_strides.to_vec()]);
    let r = shape.len() - 1;
    let v4 = shape[r] % 4 == 0
        && ss[r] == 1
        && ds[r] == 1
        && read.base % 4 == 0
        && dst_base % 4 == 0
        && (0..r).all(|k| ss[k] % 4 == 0 && ds[k] % 4 == 0)
        && src.numel() % 4 == 0
        && dst.numel() % 4 == 0;
    let (entry, run, per_inv, wg) = if v4 {
        let run = vec4_run(shape[r]);
        ("main_v4", run, 4 * run, COPY4_WG)
    } else {
        let run = crate::ops::last_axis_run(&shape);
        ("main", run, run, WG)
    };
    let invocations = (n / per_inv) as u32;
    let p = CopyParams {
        n: invocations,
        rank: shape.len() as u32,
        src_base: read.base as i32,
        dst_base: dst_base as i32,
        shape: ranked(shape.iter().map(|&d| d as u32), 1),
        src_strides: ranked(ss.iter().map(|&s| s as i32), 0),
        dst_strides: ranked(ds.iter().map(|&s| s as i32), 0),
    };
    let pipe = ctx.pipeline(&shader!("strided_copy"), entry, &[("RUN", run as f64)])?;
    dispatch_grid(ctx, label, &pipe, &[src, dst], &p, invocations.div_ceil(wg))
}

/// strided_copy.wgsl's `main_v4` workgroup size.
const COPY4_WG: u32 = 64;

crate::wgsl_struct! {
    pub(crate) struct Transpose4Params {
        copy: CopyParams,
        s_l: i32,
        d_a: i32,
        _p: [u32; 2],
    }
}

/// transpose4.wgsl where it applies: the destination's last axis L is contiguous there and
/// strided in the source, the source's contiguous axis A is another axis, both of a length
/// divisible by 4, and every base and stride a multiple of 4 (aligned vec4s on both sides).
fn transpose4_dispatch(
    ctx: &Context,
    label: &str,
    src: &GpuTensor,
    dst: &GpuTensor,
    read: &Strided,
    dst_base: i64,
    dst_strides: &[i64],
) -> Result<Option<crate::gpu::Dispatch>> {
    let r = read.shape.len();
    if r < 2 || dst_strides[r - 1] != 1 || read.strides[r - 1] == 1 {
        return Ok(None);
    }
    let l = r - 1;
    let Some(a) = (0..l).find(|&k| read.strides[k] == 1 && read.shape[k] > 1) else {
        return Ok(None);
    };
    let aligned = src.numel() % 4 == 0
        && dst.numel() % 4 == 0
        && read.base % 4 == 0
        && dst_base % 4 == 0
        && read.shape[a] % 4 == 0
        && read.shape[l] % 4 == 0
        && (0..r).all(|k| k == a || read.strides[k] % 4 == 0)
        && (0..r).all(|k| k == l || dst_strides[k] % 4 == 0);
    if !aligned {
        return Ok(None);
    }
    let mut p = CopyParams {
        n: (numel(&read.shape) / 16) as u32,
        rank: r as u32,
        src_base: read.base as i32,
        dst_base: dst_base as i32,
        shape: [1; MAX_RANK],
        src_strides: [0; MAX_RANK],
        dst_strides: [0; MAX_RANK],
    };
    for (k, &dst) in dst_strides.iter().enumerate().take(r) {
        let step = if k == a || k == l { 4 } else { 1 };
        p.shape[k] = (read.shape[k] / step) as u32;
        p.src_strides[k] = (read.strides[k] * step as i64) as i32;
        p.dst_strides[k] = (dst * step as i64) as i32;
    }
    let params = Transpose4Params {
        copy: p,
        s_l: read.strides[l] as i32,
        d_a: dst_strides[a] as i32,
        _p: [0; 2],
    };
    let pipe = ctx.pipeline(&shader!("transpose4"), "main", &[])?;
    Ok(Some(dispatch_grid(
        ctx,
        label,
        &pipe,
        &[src, dst],
        &params,
        params.copy.n.div_ceil(64),
    )?))
}

crate::wgsl_struct! {
    pub(crate) struct BlockParams {
        n: u32,
        chunk: u32,
        src_stride: u32,
        dst_stride: u32,
        src_base: u32,
        dst_base: u32,
        _p: [u32; 2],
    }
}

/// Copies `outer` contiguous blocks of `chunk` elements (the fast path of Concat and of
/// contiguous slices): one division per element instead of one per dimension.
#[allow(clippy::too_many_arguments)]
fn block_dispatch(
    ctx: &Context,
    label: &str,
    src: &GpuTensor,
    dst: &GpuTensor,
    outer: usize,
    chunk: usize,
    (src_base, src_stride): (usize, usize),
    (dst_base, dst_stride): (usize, usize),
) -> Result<crate::gpu::Dispatch> {
    // Whole, aligned vec4s: the vec4 entry, in vec4 units (4 per invocation).
    let v4 = [
        chunk,
        src_stride,
        dst_stride,
        src_base,
        dst_base,
        src.numel(),
        dst.numel(),
    ]
    .iter()
    .all(|v| v % 4 == 0);
    let q = if v4 { 4 } else { 1 };
    let n = outer * chunk / q;
    let p = BlockParams {
        n: n as u32,
        chunk: (chunk / q).max(1) as u32,
        src_stride: (src_stride / q) as u32,
        dst_stride: (dst_stride / q) as u32,
        src_base: (src_base / q) as u32,
        dst_base: (dst_base / q) as u32,
        _p: [0; 2],
    };
    let (entry, groups) = if v4 {
        ("main_v4", (n as u32).div_ceil(4 * COPY4_WG))
    } else {
        ("main", (n as u32).div_ceil(WG))
    };
    let pipe = ctx.pipeline(&shader!("block_copy"), entry, &[])?;
    dispatch_grid(ctx, label, &pipe, &[src, dst], &p, groups)
}

/// A strided read that is `outer` contiguous blocks: (outer, chunk, base, block stride).
/// Trailing dims must be complete and unit-stride; before them at most one strided dim.
fn as_blocks(read: &Strided, input: &[usize]) -> Option<(usize, usize, usize, usize)> {
    let r = read.shape.len();
    let ist = strides(input);
    if read.base < 0 || r == 0 || input.len() != r {
        return None;
    }
    let mut k = r;
    while k > 0 && read.strides[k - 1] == ist[k - 1] && read.shape[k - 1] == input[k - 1] {
        k -= 1;
    }
    let chunk: usize = read.shape[k..].iter().product();
    if k == 0 {
        return Some((1, chunk, read.base as usize, 0));
    }
    if !read.shape[..k - 1].iter().all(|&d| d == 1) {
        return None;
    }
    let d = k - 1;
    if read.strides[d] == ist[d] {
        // A unit-step partial range of dim d: one contiguous block.
        return Some((1, read.shape[d] * chunk, read.base as usize, 0));
    }
    if read.strides[d] > 0 && k < r {
        return Some((
            read.shape[d],
            chunk,
            read.base as usize,
            read.strides[d] as usize,
        ));
    }
    None
}

/// `dst` (row-major over `plan.shape`) = `src` read through `plan`: the block copy where the
/// read is contiguous blocks, else the strided copy (transpose4 where it applies). Shared by
/// the ops that are one strided read (Transpose, Slice, Expand, Tile, DepthToSpace, ...).
pub fn strided_read(
    ctx: &Context,
    label: &str,
    src: &GpuTensor,
    dst: &GpuTensor,
    plan: &Strided,
) -> Result<Prepared> {
    if numel(&plan.shape) == 0 {
        return Ok(Prepared::default());
    }
    let d = match as_blocks(plan, &src.shape) {
        Some((outer, chunk, base, stride)) => block_dispatch(
            ctx,
            label,
            src,
            dst,
            outer,
            chunk,
            (base, stride),
            (0, chunk),
        )?,
        None => copy_dispatch(ctx, label, src, dst, plan, 0, &strides(&plan.shape))?,
    };
    Ok(Prepared::one(d))
}

/// A single-input strided copy (Transpose, Slice, Expand, one Split output): the plan is
/// built from the input shape.
#[derive(Clone, Debug, PartialEq)]
pub enum StridedCopy {
    Transpose {
        perm: Vec<usize>,
    },
    /// Normalized per-dim starts and steps and the output shape.
    Slice {
        starts: Vec<i64>,
        steps: Vec<i64>,
        out: Vec<usize>,
    },
    Expand {
        out: Vec<usize>,
    },
}

impl StridedCopy {
    pub fn plan(&self, input: &[usize]) -> Result<Strided> {
        let r = input.len();
        match self {
            StridedCopy::Transpose { perm } => {
                if !is_permutation(perm, r) {
                    return Err(Error::shape(
                        "Transpose",
                        "perm",
                        format!("a permutation of {r} axes"),
                        format!("{perm:?}"),
                    ));
                }
                Ok(Strided::transpose(input, perm))
            }
            StridedCopy::Slice { starts, steps, out } => {
                if starts.len() != r || steps.len() != r || out.len() != r {
                    return Err(Error::shape(
                        "Slice",
                        "starts",
                        format!("{r} normalized starts/steps/output dims"),
                        format!("{starts:?}"),
                    ));
                }
                for k in 0..r {
                    if out[k] > 0 {
                        let last = starts[k] + (out[k] as i64 - 1) * steps[k];
                        if starts[k] < 0
                            || starts[k] >= input[k] as i64
                            || last < 0
                            || last >= input[k] as i64
                        {
                            return Err(Error::shape(
                                "Slice",
                                "input",
                                format!("dim {k} covering {}..={last}", starts[k]),
                                format!("{input:?}"),
                            ));
                        }
                    }
                }
                Ok(Strided::slice(input, starts, steps, out))
            }
            StridedCopy::Expand { out } => {
                let r2 = out.len();
                if r2 < r || (0..r).any(|i| input[i] != 1 && input[i] != out[i + r2 - r]) {
                    return Err(Error::shape(
                        "Expand",
                        "input",
                        format!("broadcastable to {out:?}"),
                        format!("{input:?}"),
                    ));
                }
                Ok(Strided::broadcast(input, out))
            }
        }
    }
}

impl Op for StridedCopy {
    fn name(&self) -> &str {
        match self {
            StridedCopy::Transpose { .. } => "Transpose",
            StridedCopy::Slice { .. } => "Slice",
            StridedCopy::Expand { .. } => "Expand",
        }
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        crate::ops::expect_inputs(self.name(), inputs.len(), 1, 1)?;
        Ok(vec![self.plan(inputs[0])?.shape])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let plan = self.plan(&inputs[0].shape)?;
        strided_read(ctx, self.name(), inputs[0], outputs[0], &plan)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let plan = self.plan(&inputs[0].shape)?;
        Ok(vec![Tensor {
            data: plan.apply(&inputs[0].data),
            shape: plan.shape,
        }])
    }
}

/// Gather along `axis` with constant indices (negative ones allowed) of shape `indices_shape`.
#[derive(Clone, Debug, PartialEq)]
pub struct Gather {
    pub axis: usize,
    pub indices: Vec<i64>,
    pub indices_shape: Vec<usize>,
}

impl Gather {
    fn normalized(&self, dim: usize) -> Result<Vec<i64>> {
        self.indices
            .iter()
            .map(|&i| {
                let j = if i < 0 { i + dim as i64 } else { i };
                if j < 0 || j >= dim as i64 {
                    Err(Error::shape(
                        "Gather",
                        "indices",
                        format!("values in [-{dim}, {dim})"),
                        i.to_string(),
                    ))
                } else {
                    Ok(j)
                }
            })
            .collect()
    }
}

crate::wgsl_struct! {
    pub(crate) struct GatherParams {
        n: u32,
        k: u32,
        axis_dim: u32,
        inner: u32,
    }
}

impl Op for Gather {
    crate::op_name!("Gather");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        crate::ops::expect_inputs("Gather", inputs.len(), 1, 1)?;
        let x = inputs[0];
        if self.axis >= x.len() {
            return Err(Error::shape(
                "Gather",
                "data",
                format!("rank > {}", self.axis),
                format!("{x:?}"),
            ));
        }
        if numel(&self.indices_shape) != self.indices.len() {
            return Err(Error::shape(
                "Gather",
                "indices",
                format!("{} values", numel(&self.indices_shape)),
                self.indices.len().to_string(),
            ));
        }
        self.normalized(x[self.axis])?;
        let mut out = x[..self.axis].to_vec();
        out.extend(&self.indices_shape);
        out.extend(&x[self.axis + 1..]);
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let x = &inputs[0].shape;
        let idx: Vec<u32> = self
            .normalized(x[self.axis])?
            .into_iter()
            .map(|i| i as u32)
            .collect();
        let n = outputs[0].numel() as u32;
        if n == 0 {
            return Ok(Prepared::default());
        }
        let inner = x[self.axis + 1..].iter().product::<usize>().max(1);
        // Slices of whole vec4s: the vec4 entry, in vec4 units, RUN vec4s per invocation.
        let v4 = inner % 4 == 0;
        let q = if v4 { 4 } else { 1 };
        let p = GatherParams {
            n: n / q,
            k: idx.len() as u32,
            axis_dim: x[self.axis] as u32,
            inner: (inner / q as usize) as u32,
        };
        let (entry, run, groups) = if v4 {
            let run = vec4_run(inner);
            ("main_v4", run, p.n.div_ceil(run as u32 * COPY4_WG))
        } else {
            ("main", 1, n.div_ceil(WG))
        };
        let pipe = ctx.pipeline(&shader!("gather"), entry, &[("RUN", run as f64)])?;
        index_dispatch(ctx, "Gather", &pipe, (inputs, outputs), &idx, &p, groups)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let out = self.output_shapes(&[&x.shape])?.remove(0);
        let idx = self.normalized(x.shape[self.axis])?;
        Ok(vec![Tensor {
            shape: out,
            data: gather_cpu(&x.data, &x.shape, self.axis, &idx),
        }])
    }
}

/// Output element type of the layout ops (always f32 on the GPU).
pub const OUT_DTYPE: DType = DType::F32;

// ---- The graph nodes: Split, Slice, Gather, Transpose, Expand (strided copies on the GPU,
// strided gathers of either dtype when folded) ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::{Data, HostTensor};

impl Strided {
    /// Applies the gather to host data of either dtype.
    pub fn apply_data(&self, d: &Data) -> Data {
        crate::map_data!(d, |v| self.apply(v))
    }
}

/// `split` sizes come from the attribute (opset < 13), the second input or an even split.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    pub axis: i64,
    pub split: Vec<usize>,
    pub num_outputs: usize,
}

impl Split {
    pub fn from_onnx(n: &OnnxNode) -> Built<Split> {
        Ok(Split {
            axis: n.attrs.int("axis", 0),
            split: n.sizes("split"),
            num_outputs: n.n_outputs,
        })
    }
    /// The start offsets along the axis and a slice per output: (starts, steps).
    fn parts(&self, cx: &NodeCx, rank: usize) -> Result<Vec<(Vec<i64>, Vec<i64>)>> {
        let a = cx.axis(self.axis, rank)?;
        let mut start = 0i64;
        Ok(self
            .split
            .iter()
            .map(|&len| {
                let mut starts = vec![0i64; rank];
                starts[a] = start;
                start += len as i64;
                (starts, vec![1; rank])
            })
            .collect())
    }
}

impl GraphOp for Split {
    crate::node_kind!("Split", host: 1);
    fn max_outputs(&self) -> usize {
        usize::MAX
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let a = cx.axis(self.axis, x.shape.len())?;
        let d = x.shape[a];
        if let Some(v) = cx.const_ints(1, "split")? {
            self.split = v.into_iter().map(|x| x.max(0) as usize).collect();
        }
        if self.split.is_empty() {
            let n = self.num_outputs.max(1);
            let chunk = d.div_ceil(n);
            self.split = (0..n)
                .map(|i| chunk.min(d.saturating_sub(i * chunk)))
                .collect();
        }
        if self.split.iter().sum::<usize>() != d || self.split.len() != cx.outputs.len() {
            return Err(cx.err(format!(
                "split {:?} does not add up to dim {d} of {:?} over {} outputs",
                self.split,
                x.shape,
                cx.outputs.len()
            )));
        }
        Ok(self
            .split
            .iter()
            .map(|&n| {
                let mut s = x.shape.to_vec();
                s[a] = n;
                (s, x.dtype)
            })
            .collect())
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(x) = cx.konst(0) else {
            return Ok(None);
        };
        let parts = self.parts(cx, x.shape.len())?;
        Ok(Some(
            parts
                .iter()
                .enumerate()
                .map(|(k, (starts, steps))| {
                    let out = cx.out_shape(k);
                    let st = Strided::slice(&x.shape, starts, steps, out);
                    HostTensor {
                        shape: out.to_vec(),
                        data: st.apply_data(&x.data),
                    }
                })
                .collect(),
        ))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let parts = self.parts(cx, cx.shape(0)?.len())?;
        Ok(parts
            .into_iter()
            .enumerate()
            .filter(|(k, _)| self.split[*k] > 0)
            .map(|(k, (starts, steps))| Kernel {
                op: Box::new(StridedCopy::Slice {
                    starts,
                    steps,
                    out: cx.out_shape(k).to_vec(),
                }),
                inputs: vec![(0, None)],
                output: (k, None),
            })
            .collect())
    }
}

/// starts/ends/axes/steps come from inputs 1..4 (constant); `infer` resolves them per axis.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Slice {
    pub starts: Vec<i64>,
    pub ends: Vec<i64>,
    pub axes: Vec<i64>,
    pub steps: Vec<i64>,
}

impl GraphOp for Slice {
    crate::node_kind!("Slice", host: 1, 2, 3, 4);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let xin = cx.input(0)?;
        let x = xin.shape;
        let st = cx.const_ints(1, "starts")?.unwrap_or_default();
        let en = cx.const_ints(2, "ends")?.unwrap_or_default();
        let ax = cx
            .const_ints(3, "axes")?
            .unwrap_or_else(|| (0..st.len() as i64).collect());
        let sp = cx
            .const_ints(4, "steps")?
            .unwrap_or_else(|| vec![1; st.len()]);
        if en.len() != st.len() || ax.len() != st.len() || sp.len() != st.len() {
            return Err(cx.err("starts, ends, axes and steps must have one length"));
        }
        let r = x.len();
        let mut fs: Vec<i64> = vec![0; r];
        let mut fe: Vec<i64> = x.iter().map(|&d| d as i64).collect();
        let mut fp: Vec<i64> = vec![1; r];
        let mut out = x.to_vec();
        for (k, &a) in cx.axes(&ax, r)?.iter().enumerate() {
            let d = x[a] as i64;
            let step = sp[k];
            if step == 0 {
                return Err(cx.err("a step of 0"));
            }
            let s = if st[k] < 0 { st[k] + d } else { st[k] };
            let e = if en[k] < 0 { en[k] + d } else { en[k] };
            let (s, e, len) = if step > 0 {
                let (s, e) = (s.clamp(0, d), e.clamp(0, d));
                (s, e, if e > s { (e - s + step - 1) / step } else { 0 })
            } else {
                let (s, e) = (s.clamp(0, d - 1), e.clamp(-1, d - 1));
                (s, e, if s > e { (s - e - step - 1) / -step } else { 0 })
            };
            fs[a] = s;
            fe[a] = e;
            fp[a] = step;
            out[a] = len as usize;
        }
        *self = Slice {
            starts: fs,
            ends: fe,
            axes: (0..r as i64).collect(),
            steps: fp,
        };
        Ok(vec![(out, xin.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        cx.fold_one(|x| {
            let st = Strided::slice(&x.shape, &self.starts, &self.steps, cx.out_shape(0));
            Ok(st.apply_data(&x.data))
        })
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = StridedCopy::Slice {
            starts: self.starts.clone(),
            steps: self.steps.clone(),
            out: cx.out_shape(0).to_vec(),
        };
        Ok(vec![Kernel::new(op, [0])])
    }
}

/// ONNX `Gather` (constant indices on the GPU).
#[derive(Clone, Debug, PartialEq)]
pub struct GatherNode {
    pub axis: i64,
}

impl GraphOp for GatherNode {
    crate::node_kind!("Gather", host: 1);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let xin = cx.input(0)?;
        let x = xin.shape;
        let a = cx.axis(self.axis, x.len())?;
        let idx = cx.shape(1)?;
        if let Some(t) = cx.konst(1) {
            if let Some(&bad) = t
                .as_i64()
                .iter()
                .find(|&&i| i < -(x[a] as i64) || i >= x[a] as i64)
            {
                return Err(cx.err(format!(
                    "index {bad} is out of range for dim {a} of size {}",
                    x[a]
                )));
            }
        }
        let mut out = x[..a].to_vec();
        out.extend(idx);
        out.extend(&x[a + 1..]);
        Ok(vec![(out, xin.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let (Some(x), Some(idx)) = (cx.konst(0), cx.konst(1)) else {
            return Ok(None);
        };
        let a = cx.axis(self.axis, x.shape.len())?;
        let d = x.shape[a] as i64;
        let idx: Vec<i64> = idx
            .as_i64()
            .iter()
            .map(|&i| if i < 0 { i + d } else { i })
            .collect();
        cx.folded(crate::map_data!(&x.data, |v| gather_cpu(
            v, &x.shape, a, &idx
        )))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let a = cx.axis(self.axis, cx.shape(0)?.len())?;
        let Some(idx) = cx.konst(1) else {
            return Err(
                cx.err("indices computed at run time (only constant indices are supported)")
            );
        };
        let op = Gather {
            axis: a,
            indices: idx.as_i64(),
            indices_shape: idx.shape.clone(),
        };
        Ok(vec![Kernel::new(op, [0])])
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct TransposeNode {
    /// Empty until `infer`: then the reversed axes.
    pub perm: Vec<usize>,
}

impl GraphOp for TransposeNode {
    crate::node_kind!("Transpose");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let xin = cx.input(0)?;
        let x = xin.shape;
        let perm = &mut self.perm;
        if perm.is_empty() {
            *perm = (0..x.len()).rev().collect();
        }
        if !is_permutation(perm, x.len()) {
            return Err(cx.err(format!(
                "perm {perm:?} is not a permutation of {} axes",
                x.len()
            )));
        }
        Ok(vec![(perm.iter().map(|&p| x[p]).collect(), xin.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        cx.fold_one(|x| Ok(Strided::transpose(&x.shape, &self.perm).apply_data(&x.data)))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = StridedCopy::Transpose {
            perm: self.perm.clone(),
        };
        Ok(vec![Kernel::new(op, [0])])
    }
}

/// ONNX `Expand`: the target shape is input 1 (constant).
#[derive(Clone, Debug, PartialEq)]
pub struct Expand;

impl GraphOp for Expand {
    crate::node_kind!("Expand", host: 1);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let want = cx
            .const_ints(1, "shape")?
            .ok_or_else(|| cx.err("shape input is required"))?;
        let want: Vec<usize> = want.iter().map(|&d| d.max(0) as usize).collect();
        Ok(vec![(cx.broadcast(x.shape, &want)?, x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        cx.fold_one(|x| Ok(Strided::broadcast(&x.shape, cx.out_shape(0)).apply_data(&x.data)))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let op = StridedCopy::Expand {
            out: cx.out_shape(0).to_vec(),
        };
        Ok(vec![Kernel::new(op, [0])])
    }
}

/// True when `perm` orders each of `rank` axes exactly once.
pub fn is_permutation(perm: &[usize], rank: usize) -> bool {
    let mut seen = vec![false; rank];
    perm.len() == rank
        && perm
            .iter()
            .all(|&p| p < rank && !std::mem::replace(&mut seen[p], true))
}
