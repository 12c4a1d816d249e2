//! The public face: load an ONNX model, inspect its inputs and outputs, run it with named
//! tensors. Loading = import (onnx) -> shape inference + constant folding -> fusions ->
//! dead-node removal -> validation (every unsupported node reported) -> compile (GPU).
//!
//! ```no_run
//! use std::collections::HashMap;
//! use bevrt::{session::Session, tensor::Tensor};
//! let mut s = Session::load("model.onnx")?;
//! let x = Tensor::zeros(&s.inputs()[0].shape);
//! let out = s.run(&HashMap::from([(s.inputs()[0].name.clone(), x)]))?;
//! for (name, t) in &out { println!("{name}: {:?}", t.shape); }
//! # Ok::<(), bevrt::Error>(())
//! ```

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::autotune::TuneCache;
use crate::gpu::Context;
use crate::graph::ir::{DType, Graph, HostTensor};
use crate::graph::passes::{dce, fold, fuse};
use crate::graph::plan::Plan;
use crate::onnx::{self, ImportOptions};
use crate::tensor::Tensor;

/// Name, shape and dtype of a graph input or output. For a model with dynamic inputs before a
/// plan exists, `shape` has 0 where `dims` is None (a symbolic dim, set by each run's inputs).
#[derive(Clone, Debug, PartialEq)]
pub struct TensorInfo {
    pub name: String,
    pub shape: Vec<usize>,
    pub dtype: DType,
    /// The declared dims: None where the model leaves a dim to the caller.
    pub dims: Vec<Option<usize>>,
    /// The value is read on the host (an integer input, or a shape / axes / bounds input):
    /// each distinct value selects its own compiled plan.
    pub host: bool,
}

/// Load-time options.
/// `Session::profile`: (op kind, total GPU ms, dispatches) slowest first, and the total ms.
pub type Profile = (Vec<(String, f64, usize)>, f64);

/// Told what a load is doing, one line per stage ("preparing N steps", "autotuning ...",
/// "compiled: N pipelines ..."); `run_bev` prints them while it loads.
#[derive(Clone)]
pub struct LoadProgress(pub Arc<dyn Fn(&str) + Send + Sync>);

impl std::fmt::Debug for LoadProgress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LoadProgress(..)")
    }
}

#[derive(Clone, Debug, Default)]
pub struct SessionOptions {
    /// Where a load reports its stages (None: nowhere).
    pub progress: Option<LoadProgress>,
    pub import: ImportOptions,
    /// Skip the fusion pass (for debugging / comparing).
    pub no_fuse: bool,
    /// Keep the local fusions but skip the subgraph ones (GridSample-from-homography ->
    /// IpmWarp, attention core -> TokenAttention), for before/after comparisons.
    pub no_subgraph_fusions: bool,
    /// The GPU context to run on; `None` = the process-wide shared one (`Context::shared`).
    pub context: Option<Arc<Context>>,
    /// Skip the kernel-variant autotune (`gpu::autotune`) and take each op's first choice.
    /// The autotune also stays off with `BEVRT_AUTOTUNE=0`.
    pub no_autotune: bool,
    /// Compiled plans kept for a model with dynamic inputs (one per distinct input shapes and
    /// host values, least recently used dropped first); 0 = [`DEFAULT_PLAN_CACHE`].
    pub plan_cache: usize,
    /// Tune nothing new: the autotune cache's choices, else each op's first choice, exactly
    /// what the load that wrote the cache ran. A second session of a model that must give the
    /// first one's bits (run_bev's extra network streams) loads this way.
    pub autotune_cached_only: bool,
}

/// How many compiled plans a session with dynamic inputs keeps by default.
pub const DEFAULT_PLAN_CACHE: usize = 8;

/// What the passes did, for `--info`-style reports.
#[derive(Clone, Debug, Default)]
pub struct LoadReport {
    pub producer: String,
    pub opset: i64,
    pub nodes_imported: usize,
    pub nodes_folded: usize,
    pub nodes_removed: usize,
    pub fusions: fuse::FuseStats,
    pub nodes_final: usize,
    pub dispatches: usize,
    pub peak_activation_bytes: u64,
    pub naive_activation_bytes: u64,
    pub constant_bytes: u64,
    pub ops: Vec<(String, usize)>,
    /// The autotune cache file (None: autotune off), its entries after loading, and the
    /// milliseconds the load spent compiling (autotune included).
    pub autotune_cache: Option<std::path::PathBuf>,
    pub autotune_entries: usize,
    pub compile_ms: f64,
}

/// One compiled plan and what it was compiled for.
struct Compiled {
    key: PlanKey,
    plan: Plan,
    inputs: Vec<TensorInfo>,
    outputs: Vec<TensorInfo>,
    report: LoadReport,
}

/// Per declared input: its shape and, for a host input, its values (as bits, exact).
type PlanKey = Vec<(Vec<usize>, Option<Vec<u64>>)>;

/// What a session with dynamic inputs recompiles from.
struct Source {
    bytes: Arc<Vec<u8>>,
    dir: Option<PathBuf>,
    what: String,
    opts: SessionOptions,
}

pub struct Session {
    ctx: Arc<Context>,
    /// The model's inputs as declared.
    declared: Vec<TensorInfo>,
    /// Some: inputs with dynamic dims or host values, compiled per distinct key.
    source: Option<Source>,
    /// Most recently used last; a static session holds exactly one.
    plans: Vec<Compiled>,
    cap: usize,
}

/// Import + passes: the optimized graph (no GPU needed).
pub fn optimize(model: onnx::Model, opts: &SessionOptions) -> Result<(Graph, LoadReport)> {
    let mut g = model.graph;
    let mut r = LoadReport {
        producer: model.producer,
        opset: model.opset,
        nodes_imported: g.nodes.len(),
        ..Default::default()
    };
    r.nodes_folded = fold::run(&mut g)?;
    r.nodes_removed = dce::run(&mut g);
    if !opts.no_fuse {
        r.fusions = fuse::run_with(&mut g, !opts.no_subgraph_fusions);
        r.nodes_removed += dce::run(&mut g);
    }
    r.nodes_final = g.nodes.len();
    r.ops = g.op_histogram();
    Ok((g, r))
}

impl Session {
    /// Loads a model file on the shared GPU context.
    pub fn load(path: impl AsRef<Path>) -> Result<Session> {
        Self::load_with(path, &SessionOptions::default())
    }

    pub fn load_with(path: impl AsRef<Path>, opts: &SessionOptions) -> Result<Session> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let dir = path.parent().map(|p| p.to_path_buf()).unwrap_or_default();
        Self::open(bytes, Some(dir), path.display().to_string(), opts)
    }

    /// Loads a model from bytes (external data files are not available this way).
    pub fn from_bytes(bytes: &[u8]) -> Result<Session> {
        Self::from_bytes_with(bytes, &SessionOptions::default())
    }

    pub fn from_bytes_with(bytes: &[u8], opts: &SessionOptions) -> Result<Session> {
        Self::open(bytes.to_vec(), None, "model bytes".into(), opts)
    }

    /// A static model (every input's shape known, no host input left unbound) compiles now;
    /// one with dynamic inputs is imported now (every unsupported op reported) and compiled
    /// per distinct input shapes and host values at run time.
    fn open(
        bytes: Vec<u8>,
        dir: Option<PathBuf>,
        what: String,
        opts: &SessionOptions,
    ) -> Result<Session> {
        let declared = match declared_infos(&bytes, &what, opts) {
            Ok(d) => d,
            // The importer's own error names the file and what is wrong with it.
            Err(e) => {
                onnx::import_bytes(&bytes, dir.as_deref(), &what, &opts.import)?;
                return Err(e);
            }
        };
        let dynamic = declared
            .iter()
            .any(|i| i.host || i.dims.iter().any(Option::is_none));
        if !dynamic {
            let model = onnx::import_bytes(&bytes, dir.as_deref(), &what, &opts.import)?;
            let compiled = compile(model, opts, Vec::new())?;
            return Ok(Session {
                ctx: context(opts)?,
                declared,
                source: None,
                plans: vec![compiled],
                cap: 1,
            });
        }
        // Import once with placeholder sizes (and zeros for host values) so that a model with
        // an op or attribute the runtime lacks fails at load, before any GPU work.
        let mut probe = opts.import.clone();
        for i in &declared {
            let shape: Vec<usize> = i.dims.iter().map(|d| d.unwrap_or(1)).collect();
            if i.host {
                let n = shape.iter().product();
                let zeros = match i.dtype {
                    DType::F32 => HostTensor::f32(shape, vec![0.0; n]),
                    _ => HostTensor::i64(shape, vec![0; n]),
                };
                probe.constant_inputs.insert(i.name.clone(), zeros);
            } else {
                probe.input_shapes.insert(i.name.clone(), shape);
            }
        }
        onnx::import_bytes(&bytes, dir.as_deref(), &what, &probe)?;
        Ok(Session {
            ctx: context(opts)?,
            declared,
            source: Some(Source {
                bytes: Arc::new(bytes),
                dir,
                what,
                opts: opts.clone(),
            }),
            plans: Vec::new(),
            cap: if opts.plan_cache == 0 {
                DEFAULT_PLAN_CACHE
            } else {
                opts.plan_cache
            },
        })
    }

    /// The plan for these inputs: cached, or compiled now (dynamic models only).
    fn select(&mut self, inputs: &HashMap<String, HostTensor>) -> Result<()> {
        let Some(src) = &self.source else {
            return Ok(());
        };
        for d in &self.declared {
            let Some(t) = inputs.get(&d.name) else {
                return Err(Error::invalid(
                    format!("input `{}`", d.name),
                    format!("is missing (shape {})", show_dims(&d.dims)),
                ));
            };
            check_given(d, t)?;
        }
        // A repeated key reuses its plan without building anything (the per-run path).
        let hit = self.plans.iter().position(|c| {
            c.key.iter().zip(&self.declared).all(|((shape, value), d)| {
                let t = &inputs[&d.name];
                t.shape == *shape && value.as_ref().is_none_or(|v| same_bits(t, v))
            })
        });
        if let Some(i) = hit {
            let c = self.plans.remove(i);
            self.plans.push(c);
            return Ok(());
        }
        let mut key = PlanKey::new();
        let mut opts = src.opts.clone();
        for d in &self.declared {
            let t = &inputs[&d.name];
            opts.import
                .input_shapes
                .insert(d.name.clone(), t.shape.clone());
            if d.host {
                opts.import
                    .constant_inputs
                    .insert(d.name.clone(), t.clone());
            }
            key.push((t.shape.clone(), d.host.then(|| value_bits(t))));
        }
        let model = onnx::import_bytes(&src.bytes, src.dir.as_deref(), &src.what, &opts.import)?;
        let compiled = compile(model, &opts, key)?;
        if self.plans.len() >= self.cap {
            self.plans.remove(0);
        }
        self.plans.push(compiled);
        Ok(())
    }

    fn current(&self) -> Result<&Compiled> {
        self.plans.last().ok_or_else(|| {
            Error::invalid(
                "session",
                "the model has dynamic inputs and no plan yet: call run (or run_host) with every input first",
            )
        })
    }

    /// The inputs of the current plan (the float tensors each run uploads); for a dynamic model
    /// before its first run, the declared inputs (`dims` None where each run decides).
    pub fn inputs(&self) -> &[TensorInfo] {
        self.plans.last().map_or(&self.declared, |c| &c.inputs)
    }
    /// The model's graph inputs as declared, host-valued ones included (`host`).
    pub fn declared_inputs(&self) -> &[TensorInfo] {
        &self.declared
    }
    /// True when plans are compiled per distinct input shapes and host values.
    pub fn is_dynamic(&self) -> bool {
        self.source.is_some()
    }
    /// The outputs of the current plan (empty for a dynamic model before its first run).
    pub fn outputs(&self) -> &[TensorInfo] {
        self.plans.last().map_or(&[], |c| &c.outputs)
    }
    /// What loading did (for a dynamic model: the current plan's load).
    pub fn report(&self) -> &LoadReport {
        static NONE: std::sync::OnceLock<LoadReport> = std::sync::OnceLock::new();
        self.plans
            .last()
            .map_or_else(|| NONE.get_or_init(LoadReport::default), |c| &c.report)
    }
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }
    /// The current plan (None for a dynamic model before its first run).
    pub fn plan(&self) -> Option<&Plan> {
        self.plans.last().map(|c| &c.plan)
    }
    /// The current plan, or an error saying a dynamic model needs a first run.
    pub fn current_plan(&self) -> Result<&Plan> {
        Ok(&self.current()?.plan)
    }
    /// Compiled plans held (dynamic models: at most `SessionOptions::plan_cache`).
    pub fn plans_cached(&self) -> usize {
        self.plans.len()
    }

    /// Checks and uploads one float input of the current plan by name.
    pub fn set_input(&mut self, name: &str, t: &Tensor) -> Result<()> {
        self.write_input(name, &t.shape, &t.data)
    }

    /// Checks one float input of the current plan by name and writes it into its buffer.
    fn write_input(&self, name: &str, shape: &[usize], data: &[f32]) -> Result<()> {
        let c = self.current()?;
        let Some(i) = c.inputs.iter().position(|x| x.name == name) else {
            let names: Vec<&str> = c.inputs.iter().map(|x| x.name.as_str()).collect();
            return Err(Error::invalid(
                format!("input `{name}`"),
                format!("the model has no such input (its inputs: {names:?})"),
            ));
        };
        let info = &c.inputs[i];
        if shape != info.shape.as_slice() {
            return Err(Error::shape(
                "Session::run",
                name,
                format!("{:?}", info.shape),
                format!("{shape:?}"),
            ));
        }
        if info.dtype != DType::F32 {
            return Err(Error::invalid(
                format!("input `{name}`"),
                format!(
                    "is {} in the model; give it to run_host (or bind it with SessionOptions::import.constant_inputs)",
                    info.dtype.name()
                ),
            ));
        }
        c.plan.write_input(&self.ctx, i, data)
    }

    /// Runs the uploaded inputs: one command buffer, one submit.
    pub fn execute(&mut self) -> Result<()> {
        self.ctx.check()?;
        self.current()?.plan.execute(&self.ctx)?;
        self.ctx.check()
    }

    /// Reads output `k` into `out` (reusing its allocation: the no-copy path for repeated runs).
    pub fn read_output_into(&self, k: usize, out: &mut Tensor) -> Result<()> {
        let c = self.current()?;
        let info = c
            .outputs
            .get(k)
            .ok_or_else(|| Error::invalid("Session::read_output_into", format!("no output {k}")))?;
        out.shape.clone_from(&info.shape);
        c.plan.read_output(&self.ctx, k, &mut out.data)
    }

    /// Runs with named float inputs (every input must be given) and returns every output by
    /// name. int64 outputs (ArgMax) come back as exact f32 values; see `outputs()[k].dtype`.
    /// Integer inputs of a dynamic model are given as exact f32 values here; `run_host` takes
    /// them typed.
    pub fn run(&mut self, inputs: &HashMap<String, Tensor>) -> Result<HashMap<String, Tensor>> {
        if self.source.is_some() {
            let host: HashMap<String, HostTensor> = inputs
                .iter()
                .map(|(k, t)| {
                    let int = self
                        .declared
                        .iter()
                        .any(|d| &d.name == k && d.dtype == DType::I64);
                    let h = if int {
                        HostTensor::i64(t.shape.clone(), t.data.iter().map(|&v| v as i64).collect())
                    } else {
                        HostTensor::from(t.clone())
                    };
                    (k.clone(), h)
                })
                .collect();
            self.reject_unknown(inputs.keys())?;
            self.select(&host)?;
            return self.run_current(|name| host.get(name).and_then(host_f32));
        }
        self.reject_unknown(inputs.keys())?;
        self.run_current(|name| {
            inputs
                .get(name)
                .map(|t| (t.shape.as_slice(), t.data.as_slice()))
        })
    }

    /// `run` with typed host tensors in and out (int64 / int32 / bool inputs, int64 outputs).
    pub fn run_host(
        &mut self,
        inputs: &HashMap<String, HostTensor>,
    ) -> Result<HashMap<String, HostTensor>> {
        self.reject_unknown(inputs.keys())?;
        if self.source.is_some() {
            self.select(inputs)?;
        } else {
            for d in &self.declared {
                if let Some(t) = inputs.get(&d.name) {
                    check_given(d, t)?;
                }
            }
        }
        let out = self.run_current(|name| inputs.get(name).and_then(host_f32))?;
        let outputs = &self.current()?.outputs;
        Ok(out
            .into_iter()
            .map(|(name, t)| {
                let int = outputs
                    .iter()
                    .any(|o| o.name == name && o.dtype == DType::I64);
                let h = if int {
                    HostTensor::i64(t.shape.clone(), t.data.iter().map(|&v| v as i64).collect())
                } else {
                    HostTensor::from(t)
                };
                (name, h)
            })
            .collect())
    }

    /// Like `run` but returns host tensors with the model's dtypes (int64 for ArgMax).
    pub fn run_typed(
        &mut self,
        inputs: &HashMap<String, Tensor>,
    ) -> Result<HashMap<String, HostTensor>> {
        let host: HashMap<String, HostTensor> = inputs
            .iter()
            .map(|(k, t)| (k.clone(), HostTensor::from(t.clone())))
            .collect();
        self.run_host(&host)
    }

    fn reject_unknown<'a>(&self, names: impl Iterator<Item = &'a String>) -> Result<()> {
        for name in names {
            if !self.declared.iter().any(|d| &d.name == name) {
                let names: Vec<&str> = self.declared.iter().map(|x| x.name.as_str()).collect();
                return Err(Error::invalid(
                    format!("input `{name}`"),
                    format!("the model has no such input (its inputs: {names:?})"),
                ));
            }
        }
        Ok(())
    }

    /// Uploads the current plan's inputs from `get`, runs, reads every output.
    fn run_current<'t>(
        &mut self,
        get: impl Fn(&str) -> Option<(&'t [usize], &'t [f32])>,
    ) -> Result<HashMap<String, Tensor>> {
        // Straight from the caller's data into the plan's buffers: no copies.
        for info in &self.current()?.inputs {
            let Some((shape, data)) = get(&info.name) else {
                return Err(Error::invalid(
                    format!("input `{}`", info.name),
                    format!("is missing (shape {:?})", info.shape),
                ));
            };
            self.write_input(&info.name, shape, data)?;
        }
        self.execute()?;
        let mut out = HashMap::new();
        for k in 0..self.outputs().len() {
            let mut t = Tensor {
                shape: vec![],
                data: vec![],
            };
            self.read_output_into(k, &mut t)?;
            out.insert(self.outputs()[k].name.clone(), t);
        }
        // A device lost or out of memory during the run: its outputs cannot be trusted.
        self.ctx.check()?;
        Ok(out)
    }

    /// GPU time of one run per dispatch (each dispatch timed in its own pass with timestamp
    /// queries), summed per op kind: (op, total ms, dispatches), slowest first; and the total.
    pub fn profile(&mut self) -> Result<Profile> {
        let c = self.current()?;
        let prof = crate::gpu::profiler::Profiler::new(&self.ctx, c.plan.dispatch_count().max(1))?;
        let times = self.ctx.run_profiled(c.plan.dispatches(), &prof)?;
        let mut by_op: HashMap<String, (f64, usize)> = HashMap::new();
        let mut total = 0.0;
        for (i, (_, ms)) in times.iter().enumerate() {
            let label = &c.plan.labels[i];
            // Labels are "node (Op)": group by the op.
            let op = label
                .rsplit_once(" (")
                .map(|(_, o)| o.trim_end_matches(')').to_string())
                .unwrap_or_else(|| label.clone());
            let e = by_op.entry(op).or_default();
            e.0 += ms;
            e.1 += 1;
            total += ms;
        }
        let mut v: Vec<(String, f64, usize)> =
            by_op.into_iter().map(|(k, (ms, n))| (k, ms, n)).collect();
        v.sort_by(|a, b| b.1.total_cmp(&a.1));
        Ok((v, total))
    }
}

fn context(opts: &SessionOptions) -> Result<Arc<Context>> {
    match &opts.context {
        Some(c) => Ok(c.clone()),
        None => Context::shared(),
    }
}

/// Optimizes and validates an imported model: every node must lower to GPU ops (one error
/// listing each that does not), still without any GPU object.
fn optimize_validated(model: onnx::Model, opts: &SessionOptions) -> Result<(Graph, LoadReport)> {
    let (g, report) = optimize(model, opts)?;
    crate::graph::plan::validate(&g)?;
    Ok((g, report))
}

/// What a load decides before any GPU work ([`plan_on_host`]).
#[derive(Debug)]
pub struct HostPlan {
    /// The optimized graph, as the plan would compile it.
    pub graph: Graph,
    /// The passes' report; the activation byte counts are the memory plan's.
    pub report: LoadReport,
    /// The runtime tensors (value ids) the memory plan is indexed by.
    pub tensors: Vec<crate::graph::ValueId>,
    pub memory: crate::graph::passes::memory::MemoryPlan,
}

/// Everything a static model's load does before it needs a device: import (`what` names the
/// bytes in errors; no folder, so external data is an error), shape inference with constant
/// folding, the passes, the check that every node lowers, and the memory plan. A model that
/// passes this fails later only on the GPU itself. No adapter is opened, so it runs anywhere:
/// the fuzz target `onnx_import` and its corpus replay (`internals::fuzzing`) use it.
pub fn plan_on_host(bytes: &[u8], what: &str, opts: &SessionOptions) -> Result<HostPlan> {
    let model = onnx::import_bytes(bytes, None, what, &opts.import)?;
    let (graph, mut report) = optimize_validated(model, opts)?;
    let (tensors, memory) = crate::graph::plan::memory_layout(&graph);
    report.peak_activation_bytes = memory.peak_bytes;
    report.naive_activation_bytes = memory.naive_bytes;
    Ok(HostPlan {
        graph,
        report,
        tensors,
        memory,
    })
}

/// Optimizes, validates (before any GPU object) and compiles an imported model.
fn compile(model: onnx::Model, opts: &SessionOptions, key: PlanKey) -> Result<Compiled> {
    let (g, mut report) = optimize_validated(model, opts)?;
    let ctx = context(opts)?;
    // A lost device fails the load at once; an older unreported error is not this load's.
    if ctx.lost().is_some() {
        ctx.check()?;
    }
    let _ = ctx.check();
    let tune_off = opts.no_autotune || std::env::var("BEVRT_AUTOTUNE").is_ok_and(|v| v == "0");
    let start = std::time::Instant::now();
    let created_before = ctx.pipelines_created();
    let say = |line: &str| {
        if let Some(p) = &opts.progress {
            (p.0)(line)
        }
    };
    let plan = if tune_off {
        Plan::compile_reporting(&ctx, &g, None, &say)?
    } else {
        let path = crate::gpu::autotune::cache_path();
        let budget = if opts.autotune_cached_only {
            Some(std::time::Duration::ZERO)
        } else {
            crate::gpu::autotune::budget_from_env()
        };
        let mut cache = TuneCache::open(path.clone()).with_budget(budget);
        if !opts.autotune_cached_only && crate::gpu::autotune::first_load(path.as_deref()) {
            cache = cache.as_first_load();
        }
        let plan = Plan::compile_reporting(&ctx, &g, Some(&mut cache), &say)?;
        cache.save();
        report.autotune_cache = path;
        report.autotune_entries = cache.len();
        plan
    };
    // Out of memory (or a lost device) while the plan's buffers and pipelines were made.
    ctx.check()?;
    let created = ctx.pipelines_created() - created_before;
    ctx.save_pipeline_cache();
    report.compile_ms = start.elapsed().as_secs_f64() * 1e3;
    say(&format!(
        "compiled: {created} pipelines created, {} dispatches, {:.1} s{}",
        plan.dispatch_count(),
        report.compile_ms / 1e3,
        if ctx.has_pipeline_cache() {
            " (driver pipeline cache on)"
        } else {
            ""
        }
    ));
    report.dispatches = plan.dispatch_count();
    report.peak_activation_bytes = plan.memory.peak_bytes;
    report.naive_activation_bytes = plan.memory.naive_bytes;
    report.constant_bytes = plan.constant_bytes;
    let info = |name: &str, shape: &[usize], dtype: DType| TensorInfo {
        name: name.to_string(),
        shape: shape.to_vec(),
        dtype,
        dims: shape.iter().map(|&d| Some(d)).collect(),
        host: false,
    };
    let inputs = plan
        .inputs
        .iter()
        .map(|(n, _, s, d)| info(n, s, *d))
        .collect();
    let outputs = plan
        .outputs
        .iter()
        .map(|(n, s, d)| info(n, s, *d))
        .collect();
    Ok(Compiled {
        key,
        plan,
        inputs,
        outputs,
        report,
    })
}

/// The model's graph inputs as declared, with what the caller bound or sized at load time.
fn declared_infos(bytes: &[u8], what: &str, opts: &SessionOptions) -> Result<Vec<TensorInfo>> {
    let declared = onnx::import::declared_inputs(bytes).map_err(|e| match e {
        Error::Data { msg, .. } => Error::data(what, msg),
        e => e,
    })?;
    let host = onnx::import::parameter_inputs(bytes)?;
    Ok(declared
        .into_iter()
        .filter(|d| !opts.import.constant_inputs.contains_key(&d.name))
        .map(|d| {
            let dtype = onnx::import::dtype_of_elem(d.elem_type).unwrap_or(DType::F32);
            let dims = match opts.import.input_shapes.get(&d.name) {
                Some(s) => s.iter().map(|&v| Some(v)).collect(),
                None if !d.has_shape => vec![None],
                None => d.dims,
            };
            TensorInfo {
                shape: dims.iter().map(|d| d.unwrap_or(0)).collect(),
                host: dtype != DType::F32 || host.contains(&d.name),
                name: d.name,
                dtype,
                dims,
            }
        })
        .collect())
}

/// A given input against its declaration: dtype, rank and every static dim.
fn check_given(d: &TensorInfo, t: &HostTensor) -> Result<()> {
    if t.dtype() != d.dtype {
        return Err(Error::invalid(
            format!("input `{}`", d.name),
            format!(
                "is {} in the model; the given tensor is {}",
                d.dtype.name(),
                t.dtype().name()
            ),
        ));
    }
    let fits = d.dims == [None]
        || (t.shape.len() == d.dims.len()
            && t.shape
                .iter()
                .zip(&d.dims)
                .all(|(&a, b)| b.is_none_or(|b| b == a)));
    if !fits {
        return Err(Error::shape(
            "Session::run",
            &d.name,
            show_dims(&d.dims),
            format!("{:?}", t.shape),
        ));
    }
    Ok(())
}

fn show_dims(dims: &[Option<usize>]) -> String {
    let v: Vec<String> = dims
        .iter()
        .map(|d| d.map_or_else(|| "?".to_string(), |v| v.to_string()))
        .collect();
    format!("[{}]", v.join(", "))
}

/// The shape and data of a float host tensor (the plan's inputs are float32; host-valued
/// inputs are part of the plan).
fn host_f32(t: &HostTensor) -> Option<(&[usize], &[f32])> {
    match &t.data {
        crate::tensor::Data::F32(v) => Some((t.shape.as_slice(), v.as_slice())),
        crate::tensor::Data::I64(_) => None,
    }
}

/// True when `t`'s values are exactly `bits` (a plan key's host value).
fn same_bits(t: &HostTensor, bits: &[u64]) -> bool {
    match &t.data {
        crate::tensor::Data::F32(v) => {
            v.len() == bits.len() && v.iter().zip(bits).all(|(x, &b)| x.to_bits() as u64 == b)
        }
        crate::tensor::Data::I64(v) => {
            v.len() == bits.len() && v.iter().zip(bits).all(|(&x, &b)| x as u64 == b)
        }
    }
}

/// A host input's values, exactly (f32 by bits), for the plan key.
fn value_bits(t: &HostTensor) -> Vec<u64> {
    match &t.data {
        crate::tensor::Data::F32(v) => v.iter().map(|x| x.to_bits() as u64).collect(),
        crate::tensor::Data::I64(v) => v.iter().map(|&x| x as u64).collect(),
    }
}
