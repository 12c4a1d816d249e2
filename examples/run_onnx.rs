//! Runs an ONNX model on the GPU: inputs from .npy files, every graph output written as
//! DIR/<name>.npy.
//!
//! `cargo run --release --example run_onnx -- MODEL --input NAME=FILE.npy [--input ...]
//!  --output-dir DIR [--bench N] [--profile] [--info] [--weights FILE.safetensors]
//!  [--dump-shaders DIR]`

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

use bevrt::onnx::npy;
use bevrt::session::{Session, SessionOptions};
use bevrt::tensor::Tensor;
use bevrt::HostTensor;
use bevrt::{Error, Result};

#[derive(Parser)]
#[command(about = "Run an ONNX model on the GPU (wgpu) with .npy inputs and outputs")]
struct Args {
    /// The .onnx model (external data files are read from its folder).
    model: PathBuf,
    /// A graph input: NAME=FILE.npy (float32, float16, float64, int64, int32, uint8 or bool).
    /// Repeat for every input.
    #[arg(long = "input", value_name = "NAME=FILE.npy")]
    inputs: Vec<String>,
    /// Where each graph output is written as <name>.npy.
    #[arg(long)]
    output_dir: PathBuf,
    /// After one warm-up run, time N runs (upload, run, read-back) and print one JSON line.
    #[arg(long, value_name = "N")]
    bench: Option<usize>,
    /// Print a per-op GPU time table (timestamp queries).
    #[arg(long)]
    profile: bool,
    /// Print the adapter and what loading did (folding, fusions, memory plan).
    #[arg(long)]
    info: bool,
    /// A safetensors file whose tensors replace or supply initializers of the same name.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Skip the IpmWarp and TokenAttention subgraph fusions (to measure them).
    #[arg(long)]
    no_subgraph_fusions: bool,
    /// Take each op's default kernel instead of the autotuned one.
    #[arg(long)]
    no_autotune: bool,
    /// Write the composed WGSL of every shader the model's pipelines use as DIR/<name>.wgsl
    /// (the same as BEVRT_DUMP_SHADERS=DIR).
    #[arg(long, value_name = "DIR")]
    dump_shaders: Option<PathBuf>,
}

fn run(args: Args) -> Result<()> {
    let mut feeds: HashMap<String, HostTensor> = HashMap::new();
    let mut opts = SessionOptions::default();
    opts.import.weights = args.weights.clone();
    opts.no_subgraph_fusions = args.no_subgraph_fusions;
    opts.no_autotune = args.no_autotune;
    for spec in &args.inputs {
        let (name, file) = spec
            .split_once('=')
            .ok_or_else(|| Error::invalid(format!("--input {spec}"), "expected NAME=FILE.npy"))?;
        // Any dtype the runtime takes: float32/16/64, int64/32, uint8, bool. Integer inputs
        // and shape-deciding ones are read on the host, a plan per distinct value.
        let t = npy::read(std::path::Path::new(file), true)?;
        opts.import
            .input_shapes
            .insert(name.to_string(), t.shape.clone());
        if feeds.insert(name.to_string(), t).is_some() {
            return Err(Error::invalid(format!("--input {name}"), "given twice"));
        }
    }
    if let Some(dir) = &args.dump_shaders {
        // The session runs on the shared context; set before loading compiles the pipelines.
        bevrt::internals::gpu::Context::shared()?.dump_shaders_to(dir)?;
    }
    // An input the model does not have: the error says which inputs it does have.
    let mut s = Session::load_with(&args.model, &opts)?;
    // A model with host-valued inputs compiles its plan on the first run: run before --info.
    let out = s.run_host(&feeds)?;
    if args.info {
        let r = s.report();
        eprintln!("adapter: {}", s.context().describe());
        eprintln!(
            "model: {} (opset {}, producer `{}`)",
            args.model.display(),
            r.opset,
            r.producer
        );
        eprintln!(
            "nodes: {} imported, {} folded, {} removed, {} after passes; {} dispatches",
            r.nodes_imported, r.nodes_folded, r.nodes_removed, r.nodes_final, r.dispatches
        );
        eprintln!("fusions: {:?}", r.fusions);
        eprintln!(
            "memory: {:.2} MiB activations with reuse ({:.2} MiB without), {:.2} MiB constants",
            r.peak_activation_bytes as f64 / 1048576.0,
            r.naive_activation_bytes as f64 / 1048576.0,
            r.constant_bytes as f64 / 1048576.0
        );
        eprintln!("ops: {:?}", r.ops);
        for i in s.inputs() {
            eprintln!("input  {} {:?} {}", i.name, i.shape, i.dtype.name());
        }
        for o in s.outputs() {
            eprintln!("output {} {:?} {}", o.name, o.shape, o.dtype.name());
        }
    }
    std::fs::create_dir_all(&args.output_dir).map_err(|e| Error::io(&args.output_dir, e))?;
    for o in s.outputs() {
        npy::write(
            &args
                .output_dir
                .join(format!("{}.npy", npy::file_name(&o.name))),
            &out[&o.name],
        )?;
    }
    if let Some(n) = args.bench {
        if n == 0 {
            return Err(Error::invalid("--bench", "N must be at least 1"));
        }
        // The same loop as `examples/bench` (src/bench.rs), so both report the same median.
        // The plan's float inputs (host-valued ones are part of the plan).
        let floats: HashMap<String, Tensor> = s
            .inputs()
            .iter()
            .filter_map(|i| feeds.get(&i.name).map(|t| (i.name.clone(), t.to_tensor())))
            .collect();
        let mut frame = bevrt::bench::Frame::new(&s, &floats)?;
        let stats = bevrt::bench::bench_frames(&mut s, &mut frame, 1, n)?;
        println!(
            "{{\"median_ms\": {:.3}, \"p90_ms\": {:.3}, \"runs\": {n}}}",
            stats.median_ms, stats.p90_ms
        );
    }
    if args.profile {
        let (rows, total) = s.profile()?;
        eprintln!(
            "{:<24} {:>10} {:>7} {:>11}",
            "op", "GPU ms", "share", "dispatches"
        );
        for (op, t, k) in &rows {
            eprintln!(
                "{op:<24} {t:>10.3} {:>6.1}% {k:>11}",
                100.0 * t / total.max(1e-12)
            );
        }
        eprintln!("{:<24} {total:>10.3}", "total (one pass per dispatch)");
    }
    Ok(())
}

fn main() -> ExitCode {
    env_logger::init();
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
