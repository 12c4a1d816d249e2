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
use std::path::Path;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::autotune::TuneCache;
use crate::gpu::Context;
use crate::graph::ir::{DType, Graph, HostTensor};
use crate::graph::passes::{dce, fold, fuse};
use crate::graph::plan::Plan;
use crate::onnx::{self, ImportOptions};
use crate::tensor::Tensor;

/// Name, static shape and dtype of a graph input or output.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorInfo {
    pub name: String,
    pub shape: Vec<usize>,
    pub dtype: DType,
}

/// Load-time options.
/// `Session::profile`: (op kind, total GPU ms, dispatches) slowest first, and the total ms.
pub type Profile = (Vec<(String, f64, usize)>, f64);

#[derive(Clone, Debug, Default)]
pub struct SessionOptions {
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
}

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

pub struct Session {
    ctx: Arc<Context>,
    plan: Plan,
    inputs: Vec<TensorInfo>,
    outputs: Vec<TensorInfo>,
    report: LoadReport,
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
        let model = onnx::load(path.as_ref(), &opts.import)?;
        Self::build(model, opts)
    }

    /// Loads a model from bytes (external data files are not available this way).
    pub fn from_bytes(bytes: &[u8]) -> Result<Session> {
        Self::from_bytes_with(bytes, &SessionOptions::default())
    }

    pub fn from_bytes_with(bytes: &[u8], opts: &SessionOptions) -> Result<Session> {
        let model = onnx::import_bytes(bytes, None, "model bytes", &opts.import)?;
        Self::build(model, opts)
    }

    fn build(model: onnx::Model, opts: &SessionOptions) -> Result<Session> {
        let (g, mut report) = optimize(model, opts)?;
        // Validation happens inside compile before any GPU object is created; but check it
        // before even opening the adapter so a bad model fails without a GPU.
        crate::graph::plan::validate(&g)?;
        let ctx = match &opts.context {
            Some(c) => c.clone(),
            None => Context::shared()?,
        };
        let tune_off = opts.no_autotune || std::env::var("BEVRT_AUTOTUNE").is_ok_and(|v| v == "0");
        let start = std::time::Instant::now();
        let plan = if tune_off {
            Plan::compile(&ctx, &g)?
        } else {
            let path = crate::gpu::autotune::cache_path();
            let mut cache = TuneCache::open(path.clone());
            let plan = Plan::compile_with(&ctx, &g, Some(&mut cache))?;
            cache.save();
            report.autotune_cache = path;
            report.autotune_entries = cache.len();
            plan
        };
        report.compile_ms = start.elapsed().as_secs_f64() * 1e3;
        report.dispatches = plan.dispatch_count();
        report.peak_activation_bytes = plan.memory.peak_bytes;
        report.naive_activation_bytes = plan.memory.naive_bytes;
        report.constant_bytes = plan.constant_bytes;
        let inputs = plan
            .inputs
            .iter()
            .map(|(n, _, s, d)| TensorInfo {
                name: n.clone(),
                shape: s.clone(),
                dtype: *d,
            })
            .collect();
        let outputs = plan
            .outputs
            .iter()
            .map(|(n, s, d)| TensorInfo {
                name: n.clone(),
                shape: s.clone(),
                dtype: *d,
            })
            .collect();
        Ok(Session {
            ctx,
            plan,
            inputs,
            outputs,
            report,
        })
    }

    pub fn inputs(&self) -> &[TensorInfo] {
        &self.inputs
    }
    pub fn outputs(&self) -> &[TensorInfo] {
        &self.outputs
    }
    pub fn report(&self) -> &LoadReport {
        &self.report
    }
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Checks and uploads one input by name.
    pub fn set_input(&mut self, name: &str, t: &Tensor) -> Result<()> {
        let Some(i) = self.inputs.iter().position(|x| x.name == name) else {
            let names: Vec<&str> = self.inputs.iter().map(|x| x.name.as_str()).collect();
            return Err(Error::invalid(
                format!("input `{name}`"),
                format!("the model has no such input (its inputs: {names:?})"),
            ));
        };
        let info = &self.inputs[i];
        if t.shape != info.shape {
            return Err(Error::shape(
                "Session::run",
                name,
                format!("{:?}", info.shape),
                format!("{:?}", t.shape),
            ));
        }
        if info.dtype != DType::F32 {
            return Err(Error::invalid(
                format!("input `{name}`"),
                format!(
                    "is {} in the model; bind it with SessionOptions::import.constant_inputs",
                    info.dtype.name()
                ),
            ));
        }
        self.plan.write_input(&self.ctx, i, &t.data)
    }

    /// Runs the uploaded inputs: one command buffer, one submit.
    pub fn execute(&mut self) -> Result<()> {
        self.plan.execute(&self.ctx)
    }

    /// Reads output `k` into `out` (reusing its allocation: the no-copy path for repeated runs).
    pub fn read_output_into(&self, k: usize, out: &mut Tensor) -> Result<()> {
        out.shape.clone_from(&self.outputs[k].shape);
        self.plan.read_output(&self.ctx, k, &mut out.data)
    }

    /// Runs with named inputs (every input must be given) and returns every output by name.
    /// int64 outputs (ArgMax) come back as exact f32 values; see `outputs()[k].dtype`.
    pub fn run(&mut self, inputs: &HashMap<String, Tensor>) -> Result<HashMap<String, Tensor>> {
        for name in inputs.keys() {
            self.set_input(name, &inputs[name])?;
        }
        if let Some(missing) = self.inputs.iter().find(|i| !inputs.contains_key(&i.name)) {
            return Err(Error::invalid(
                format!("input `{}`", missing.name),
                format!("is missing (shape {:?})", missing.shape),
            ));
        }
        self.execute()?;
        let mut out = HashMap::new();
        for k in 0..self.outputs.len() {
            let mut t = Tensor {
                shape: vec![],
                data: vec![],
            };
            self.read_output_into(k, &mut t)?;
            out.insert(self.outputs[k].name.clone(), t);
        }
        Ok(out)
    }

    /// GPU time of one run per dispatch (each dispatch timed in its own pass with timestamp
    /// queries), summed per op kind: (op, total ms, dispatches), slowest first; and the total.
    pub fn profile(&mut self) -> Result<Profile> {
        let prof =
            crate::gpu::profiler::Profiler::new(&self.ctx, self.plan.dispatch_count().max(1))?;
        let times = self.ctx.run_profiled(self.plan.dispatches(), &prof)?;
        let mut by_op: HashMap<String, (f64, usize)> = HashMap::new();
        let mut total = 0.0;
        for (i, (_, ms)) in times.iter().enumerate() {
            let label = &self.plan.labels[i];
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

    /// Like `run` but returns host tensors with the model's dtypes (int64 for ArgMax).
    pub fn run_typed(
        &mut self,
        inputs: &HashMap<String, Tensor>,
    ) -> Result<HashMap<String, HostTensor>> {
        let out = self.run(inputs)?;
        Ok(out
            .into_iter()
            .map(|(name, t)| {
                let int = self
                    .outputs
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
}
