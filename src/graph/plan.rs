//! The compiled plan (executor): built once from an optimized graph, it holds every pipeline,
//! bind group, buffer and uploaded constant; a run writes the inputs, records every dispatch
//! into one command encoder, submits once and reads the outputs back. A steady-state run
//! creates no pipeline and allocates no GPU memory.

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::gpu::autotune::TuneCache;
use crate::gpu::{Context, Dispatch};
use crate::graph::ir::*;
use crate::graph::lower::{int_repr, lower, IntRepr, Step};
use crate::graph::passes::memory::{self, MemoryPlan};
use crate::ops::divide;
use crate::tensor::{DType as GpuDType, GpuTensor};

/// Where a graph output comes from.
enum OutSrc {
    /// A GPU buffer; `u32`: it holds u32 indices (ArgMax), read back as exact floats.
    Gpu {
        t: GpuTensor,
        u32: bool,
    },
    Const(HostTensor),
}

pub struct Plan {
    pub inputs: Vec<(String, ValueId, Vec<usize>, DType)>,
    pub outputs: Vec<(String, Vec<usize>, DType)>,
    input_gpu: Vec<GpuTensor>,
    out_src: Vec<OutSrc>,
    dispatches: Vec<Dispatch>,
    /// Node label of each dispatch (profiles).
    pub labels: Vec<String>,
    _keep: Vec<GpuTensor>,
    pub memory: MemoryPlan,
    /// Bytes of constants uploaded to the GPU.
    pub constant_bytes: u64,
}

/// Checks every node lowers to GPU ops; returns the steps, or one error listing all problems.
pub fn validate(g: &Graph) -> Result<Vec<Vec<Step>>> {
    let mut steps = Vec::new();
    let mut issues = Vec::new();
    for i in 0..g.nodes.len() {
        match lower(g, i) {
            Ok(s) => steps.push(s),
            Err(Error::Onnx { node, op, msg }) => {
                issues.push(format!("node `{node}` ({op}): {msg}"))
            }
            Err(e) => issues.push(format!(
                "node `{}` ({}): {e}",
                g.nodes[i].name,
                g.nodes[i].op.kind()
            )),
        }
    }
    for (k, &o) in g.outputs.iter().enumerate() {
        let v = &g.values[o];
        if v.konst.is_none() && v.dtype == DType::I64 && int_repr(g, o).is_none() {
            issues.push(format!("graph output `{}`: int64 values computed at run time are only supported as indices (ArgMax, TopK) and from the ops on bools and exact small integers (comparisons, logic, Where)", g.output_names[k]));
        }
    }
    if !issues.is_empty() {
        return Err(Error::Unsupported { items: issues });
    }
    Ok(steps)
}

/// The runtime tensors of `g` (values fed or computed at run time, in value order) and their
/// memory plan (slots shared by liveness, views aliasing their input): everything the plan
/// decides about buffers, before any GPU object exists.
pub fn memory_layout(g: &Graph) -> (Vec<ValueId>, MemoryPlan) {
    // Alias roots: views share their input's buffer.
    let nv = g.values.len();
    let mut root: Vec<usize> = (0..nv).collect();
    let mut def: Vec<Option<usize>> = vec![None; nv];
    let mut last: Vec<Option<usize>> = vec![None; nv];
    for (i, n) in g.nodes.iter().enumerate() {
        for &o in &n.outputs {
            def[o] = Some(i);
        }
        if n.op.is_view() {
            if let (Some(x), Some(&o)) = (n.input(0), n.outputs.first()) {
                if g.values[x].konst.is_none() {
                    root[o] = root[x];
                }
            }
        }
        for v in n.inputs.iter().flatten() {
            last[*v] = Some(i);
        }
    }
    let runtime = |v: ValueId| g.values[v].konst.is_none();
    let (offset, in_place) = concats_in_place(g, &mut root, &def);
    // Tensors of the memory plan: runtime values only.
    let mut index = vec![usize::MAX; nv];
    let mut tensors = Vec::new();
    for v in 0..nv {
        if runtime(v) && (def[v].is_some() || g.inputs.contains(&v)) {
            index[v] = tensors.len();
            tensors.push(v);
        }
    }
    let mt: Vec<memory::Tensor> = tensors
        .iter()
        .map(|&v| memory::Tensor {
            numel: g.values[v].shape.iter().product::<usize>(),
            def: def[v],
            root: index[root[v]],
            pinned: g.inputs.contains(&v) || g.outputs.contains(&v),
            last_use: last[v],
            offset: offset[v],
        })
        .collect();
    let mut mplan = memory::plan(&mt, g.nodes.len());
    mplan.in_place = in_place;
    (tensors, mplan)
}

/// Element alignment of a Concat part's offset (256 bytes: WebGPU's default storage-offset
/// alignment, which every adapter meets).
const PART_ALIGN: usize = 64;

/// Concats written in place: where a Concat's inputs are contiguous blocks of its output (the
/// dims before its axis are all 1: a channel concat of one image, a batch concat), each input
/// (its alias root, with every view of it) becomes a part of the output's buffer at its
/// offset, its producer writes there, and the Concat runs no dispatch. Only where every input
/// is a distinct runtime f32 value that no other Concat placed, is not a graph output, starts
/// on an aligned offset, and no op writing a part reads the output's buffer (a dense block's
/// `concat(x, f(x))` stays a copy). Roots are updated in `root`; returns each value's element
/// offset in its root and the Concats placed.
fn concats_in_place(
    g: &Graph,
    root: &mut [usize],
    def: &[Option<usize>],
) -> (Vec<usize>, Vec<usize>) {
    let nv = g.values.len();
    let mut offset = vec![0usize; nv];
    let mut in_place = Vec::new();
    let numel = |v: ValueId| g.values[v].shape.iter().product::<usize>();
    for (i, n) in g.nodes.iter().enumerate() {
        let Op::Concat(c) = &n.op else { continue };
        let Some(&o) = n.outputs.first() else {
            continue;
        };
        let out = &g.values[o].shape;
        let rank = out.len() as i64;
        let axis = if c.axis < 0 { c.axis + rank } else { c.axis };
        if axis < 0 || axis >= rank || out[..axis as usize].iter().any(|&d| d != 1) {
            continue;
        }
        let ins: Vec<ValueId> = n.inputs.iter().flatten().copied().collect();
        let r_out = root[o];
        let roots: Vec<usize> = ins.iter().map(|&x| root[x]).collect();
        let ok_value = |x: ValueId| {
            let v = &g.values[x];
            v.konst.is_none() && v.dtype == DType::F32 && !g.outputs.contains(&x)
        };
        let mut distinct = roots.clone();
        distinct.sort_unstable();
        distinct.dedup();
        let mut starts = Vec::with_capacity(ins.len());
        let mut at = 0;
        for &x in &ins {
            starts.push(at);
            at += numel(x);
        }
        let placeable = distinct.len() == roots.len()
            && !roots.contains(&r_out)
            && ins.iter().zip(&roots).all(|(&x, &r)| {
                // The part is its root whole (a view of the same size), at offset 0 of it, and
                // no value outside this concat's output shares the root's buffer yet.
                ok_value(x)
                    && ok_value(r)
                    && numel(r) == numel(x)
                    && offset[x] == 0
                    && g.outputs.iter().all(|&go| root[go] != r)
            })
            && starts.iter().all(|s| s % PART_ALIGN == 0);
        if !placeable {
            continue;
        }
        // Every op writing into the placed buffer (the parts' producers) must not read it.
        let mut members: Vec<usize> = roots.clone();
        members.push(r_out);
        let in_buffer = |v: ValueId, members: &[usize]| members.contains(&root[v]);
        let writers: Vec<usize> = (0..nv)
            .filter(|&v| roots.contains(&root[v]) && !g.nodes[def[v].unwrap_or(i)].op.is_view())
            .filter_map(|v| def[v])
            .filter(|d| *d != i && !in_place.contains(d))
            .collect();
        let conflict = writers.iter().any(|&w| {
            g.nodes[w]
                .inputs
                .iter()
                .flatten()
                .any(|&v| in_buffer(v, &members))
        });
        if conflict {
            continue;
        }
        for (k, &r) in roots.iter().enumerate() {
            for v in 0..nv {
                if root[v] == r {
                    root[v] = r_out;
                    offset[v] += offset[o] + starts[k];
                }
            }
        }
        in_place.push(i);
    }
    (offset, in_place)
}

impl Plan {
    pub fn compile(ctx: &Context, g: &Graph) -> Result<Plan> {
        Self::compile_with(ctx, g, None)
    }

    /// `compile`, choosing among an op's interchangeable kernels (`Op::variants`) by the
    /// autotune cache: a cached choice is taken as is; otherwise every variant is prepared on
    /// the step's real buffers, timed, and the fastest kept and recorded.
    pub fn compile_with(ctx: &Context, g: &Graph, tune: Option<&mut TuneCache>) -> Result<Plan> {
        Self::compile_reporting(ctx, g, tune, &|_| {})
    }

    /// `compile_with`, telling `progress` what it is doing (one line per stage: the steps
    /// being prepared, each signature being autotuned), for a caller that shows a load.
    ///
    /// Autotune candidates of one signature are prepared in parallel (one thread each: their
    /// shader modules and pipelines compile concurrently), then timed one after the other.
    /// Where the cache's time budget is spent (`TuneCache::with_budget`), a signature not in
    /// the cache takes the op's first choice and is left for a later load.
    pub fn compile_reporting(
        ctx: &Context,
        g: &Graph,
        mut tune: Option<&mut TuneCache>,
        progress: &dyn Fn(&str),
    ) -> Result<Plan> {
        let steps = validate(g)?;
        progress(&format!(
            "preparing {} steps",
            steps.iter().map(Vec::len).sum::<usize>()
        ));
        let mut tuned = 0usize;
        let (tensors, mplan) = memory_layout(g);
        // Buffers, then a view per tensor.
        let slots: Vec<GpuTensor> = mplan
            .slot_numel
            .iter()
            .map(|&n| ctx.empty(&[n.max(1)], GpuDType::F32))
            .collect::<Result<_>>()?;
        let mut gpu: HashMap<ValueId, GpuTensor> = HashMap::new();
        for (k, &v) in tensors.iter().enumerate() {
            let Some(s) = mplan.slot[k] else { continue };
            let shape = g.values[v].shape.clone();
            let n: usize = shape.iter().product();
            let t = if n == 0 {
                slots[s].clone()
            } else if mplan.offset[k] > 0 || n < slots[s].numel() {
                // A part of a Concat's buffer written in place.
                slots[s].part(mplan.offset[k], shape)?
            } else {
                slots[s].reshaped(shape)?
            };
            gpu.insert(v, t);
        }
        // Constants read by GPU steps.
        let mut constant_bytes = 0;
        for st in steps.iter().flatten() {
            for (v, _) in &st.inputs {
                if let (Some(c), false) = (g.konst(*v), gpu.contains_key(v)) {
                    let t = c.to_tensor();
                    constant_bytes += 4 * t.numel() as u64;
                    gpu.insert(*v, ctx.upload(&t)?);
                }
            }
        }
        // Prepare every step (pipelines, bind groups, prepacked weights).
        let mut dispatches = Vec::new();
        let mut labels = Vec::new();
        let mut keep = Vec::new();
        for st in steps.into_iter().flatten() {
            if mplan.in_place.contains(&st.node) {
                continue; // its inputs were written where it would copy them
            }
            let view = |v: ValueId, s: &Option<Vec<usize>>| -> Result<GpuTensor> {
                let t = gpu.get(&v).ok_or_else(|| {
                    Error::invalid(
                        &st.label,
                        format!("value `{}` has no buffer", g.values[v].name),
                    )
                })?;
                match s {
                    Some(s) => t.reshaped(s.clone()),
                    None => Ok(t.clone()),
                }
            };
            let ins: Vec<GpuTensor> = st
                .inputs
                .iter()
                .map(|(v, s)| view(*v, s))
                .collect::<Result<_>>()?;
            let mut out = view(st.output.0, &st.output.1)?;
            if g.values[st.output.0].dtype == DType::I64
                && int_repr(g, st.output.0) == Some(IntRepr::U32)
            {
                // Index outputs (ArgMax, TopK) are u32 words in the (4-byte) buffer.
                out = relabel_u32(ctx, &out)?;
                gpu.insert(st.output.0, out.clone());
            }
            let in_refs: Vec<&GpuTensor> = ins.iter().collect();
            let node_err = |e: Error| {
                Error::onnx(
                    &g.nodes[st.node].name,
                    g.nodes[st.node].op.kind(),
                    e.to_string(),
                )
            };
            let shapes: Vec<&[usize]> = in_refs.iter().map(|t| t.shape.as_slice()).collect();
            // A step over the storage-binding limit runs in pieces (`ops::divide`) of the op's
            // first choice: the autotune times whole steps only.
            let limit = ctx.limits.max_storage_buffer_binding_size;
            let fits = in_refs.iter().chain([&&out]).all(|t| t.bytes() <= limit);
            let variants = match tune.as_deref() {
                Some(_) if fits => st.op.variants(ctx, &shapes).filter(|v| v.1.len() > 1),
                _ => None,
            };
            let p = match (tune.as_deref_mut(), variants) {
                (Some(cache), Some((signature, ops))) => {
                    // The candidates belong to the key: a run with other kernels available
                    // (BEVRT_SUBGROUPS=0, another adapter) must not reuse or overwrite this
                    // choice; so does the kernels' generation (a choice timed against an older
                    // kernel of a candidate is timed again).
                    let names: Vec<&str> = ops.iter().map(|(n, _)| n.as_str()).collect();
                    let key = format!(
                        "{} | {} | {signature} | {}",
                        ctx.describe(),
                        crate::gpu::autotune::GENERATION,
                        names.join(" / ")
                    );
                    let cached = cache
                        .get(&key)
                        .and_then(|name| ops.iter().position(|(n, _)| n == name));
                    if let Some(i) = cached {
                        ops[i].1.prepare(ctx, &in_refs, &[&out]).map_err(node_err)?
                    } else if !cache.budget_left() {
                        // Budget spent: the first choice (what the op picks untuned), unrecorded.
                        cache.skip();
                        st.op.prepare(ctx, &in_refs, &[&out]).map_err(node_err)?
                    } else {
                        tuned += 1;
                        progress(&format!(
                            "autotuning {} ({} candidates: {}; {:.1} s spent)",
                            st.label,
                            ops.len(),
                            names.join(", "),
                            cache.spent().as_secs_f64()
                        ));
                        let start = std::time::Instant::now();
                        let mut prepared = prepare_parallel(ctx, &ops, &in_refs, &out)
                            .into_iter()
                            .collect::<Result<Vec<_>>>()
                            .map_err(node_err)?;
                        let named: Vec<(&str, &[Dispatch])> = ops
                            .iter()
                            .zip(&prepared)
                            .map(|((n, _), p)| (n.as_str(), p.dispatches.as_slice()))
                            .collect();
                        let i = cache.measure(ctx, &key, &named);
                        cache.spend(start.elapsed());
                        prepared.swap_remove(i.map_err(node_err)?)
                    }
                }
                _ => divide::prepare(ctx, st.op.as_ref(), &in_refs, &[&out]).map_err(node_err)?,
            };
            for d in p.dispatches {
                labels.push(st.label.clone());
                dispatches.push(d);
            }
            keep.extend(p.keep);
        }
        if let Some(cache) = tune.as_deref() {
            if tuned > 0 || cache.skipped() > 0 {
                progress(&format!(
                    "autotuned {tuned} signatures in {:.1} s{}",
                    cache.spent().as_secs_f64(),
                    match cache.skipped() {
                        0 => String::new(),
                        n if cache.is_first_load() => format!(
                            ", {n} steps left to later loads (a machine's first load tunes nothing)"
                        ),
                        n => format!(", {n} steps left to later loads (budget spent)"),
                    }
                ));
            }
        }
        let mut out_src = Vec::new();
        let mut outputs = Vec::new();
        for (k, &o) in g.outputs.iter().enumerate() {
            let v = &g.values[o];
            outputs.push((g.output_names[k].clone(), v.shape.clone(), v.dtype));
            out_src.push(match g.konst(o) {
                Some(c) => OutSrc::Const(c.clone()),
                None if v.shape.iter().product::<usize>() == 0 => OutSrc::Const(HostTensor {
                    shape: v.shape.clone(),
                    data: match v.dtype {
                        DType::F32 => Data::F32(vec![]),
                        _ => Data::I64(vec![]),
                    },
                }),
                None => {
                    let t = gpu.get(&o).ok_or_else(|| {
                        Error::invalid(
                            format!("graph output `{}`", g.output_names[k]),
                            "has no buffer",
                        )
                    })?;
                    let u32 = v.dtype == DType::I64 && int_repr(g, o) == Some(IntRepr::U32);
                    OutSrc::Gpu { t: t.clone(), u32 }
                }
            });
        }
        let mut inputs = Vec::new();
        let mut input_gpu = Vec::new();
        for &i in &g.inputs {
            let v = &g.values[i];
            inputs.push((v.name.clone(), i, v.shape.clone(), v.dtype));
            input_gpu.push(
                gpu.get(&i)
                    .cloned()
                    .unwrap_or(ctx.empty(&[1], GpuDType::F32)?),
            );
        }
        // Bind groups do not own pooled buffers: the plan must hold every slot and constant, or
        // they go back to the pool at the end of compile and the next allocation (another
        // session, a one-off op) would share them with this plan.
        keep.extend(slots);
        keep.extend(gpu.into_values());
        Ok(Plan {
            inputs,
            outputs,
            input_gpu,
            out_src,
            dispatches,
            labels,
            _keep: keep,
            memory: mplan,
            constant_bytes,
        })
    }

    /// Uploads input `i` (shape and dtype checked by the caller).
    pub fn write_input(&self, ctx: &Context, i: usize, data: &[f32]) -> Result<()> {
        if data.is_empty() {
            return Ok(()); // an empty input has a placeholder buffer and no readers
        }
        ctx.write(&self.input_gpu[i], data)
    }

    /// Records every dispatch into one encoder, submits it and waits.
    pub fn execute(&self, ctx: &Context) -> Result<()> {
        ctx.run(&self.dispatches)
    }

    /// Reads output `k` back into `out` (f32; int64 indices and bools as exact floats).
    pub fn read_output(&self, ctx: &Context, k: usize, out: &mut Vec<f32>) -> Result<()> {
        match &self.out_src[k] {
            OutSrc::Const(c) => {
                *out = c.as_f32();
            }
            OutSrc::Gpu { t, u32: true } => {
                let words = ctx.download_u32(t)?;
                out.clear();
                out.extend(words.iter().map(|&w| w as f32));
            }
            OutSrc::Gpu { t, u32: false } => {
                out.resize(t.numel(), 0.0);
                ctx.read_words(t, bytemuck::cast_slice_mut(out.as_mut_slice()))?;
            }
        }
        Ok(())
    }

    pub fn dispatch_count(&self) -> usize {
        self.dispatches.len()
    }

    pub fn dispatches(&self) -> &[Dispatch] {
        &self.dispatches
    }
}

/// Prepares every candidate on its own thread (results in the candidates' order; a panic in
/// one is resumed here).
fn prepare_parallel(
    ctx: &Context,
    ops: &[(String, Box<dyn crate::ops::Op + Send + Sync>)],
    inputs: &[&GpuTensor],
    out: &GpuTensor,
) -> Vec<Result<crate::ops::Prepared>> {
    std::thread::scope(|s| {
        let handles: Vec<_> = ops
            .iter()
            .map(|(_, op)| s.spawn(move || op.prepare(ctx, inputs, &[out])))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    })
}

/// The same buffer labelled as u32 (index outputs: ArgMax, TopK).
fn relabel_u32(_ctx: &Context, t: &GpuTensor) -> Result<GpuTensor> {
    let mut u = t.clone();
    u.dtype = GpuDType::U32;
    Ok(u)
}
