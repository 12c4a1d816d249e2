//! Frame latency of the shipped BEV network (default) or any ONNX model (docs/performance.md).
//!
//! `cargo run --release --example bench -- [--model FILE] [--frames N] [--json]
//!  [--input NAME=FILE.npy ...] [--write-inputs DIR] [--output-dir DIR]`
//!
//! Inputs: `--input` .npy files; otherwise a BEV network (inputs front/rear/left/right
//! [1, C, h, w] and homographies [4, 3, 3]) gets a real frame of examples/data, one-hot at its
//! size, and the rig's homographies; any other model gets uniform random inputs in [-1, 1)
//! of the declared shapes (seed `--seed`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use bevrt::bench;

use bevrt::bev::geometry::CropResize;
use bevrt::bev::imageio::read_rgb8;
use bevrt::bev::{Palette, Rig};
use bevrt::internals::graph::ir::{DType, HostTensor};
use bevrt::onnx::npy;
use bevrt::pipeline::network::{grid_factor, BevNetwork, HOMOGRAPHIES};
use bevrt::pipeline::{default_input, default_model};
use bevrt::session::{Session, SessionOptions, TensorInfo};
use bevrt::tensor::Tensor;
use bevrt::{Error, Result};

const CAMERAS: [&str; 4] = ["front", "rear", "left", "right"];

#[derive(Parser)]
#[command(
    about = "Frame latency (upload + run + read-back), GPU time, per-op profile and peak memory of an ONNX model"
)]
struct Args {
    /// The .onnx model [default: the shipped network weights/bev_unetxst.onnx].
    #[arg(long)]
    model: Option<PathBuf>,
    /// Take each op's default kernel instead of the autotuned one (see docs/performance.md).
    #[arg(long)]
    no_autotune: bool,
    /// Timed frames (after the warm-up).
    #[arg(long, default_value_t = 20)]
    frames: usize,
    /// Untimed warm-up frames.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Profiled runs (each dispatch in its own timed pass) for the per-op table; 0: none.
    #[arg(long, default_value_t = 3)]
    profile_runs: usize,
    /// Runs timed on the GPU alone (timestamps) [default: --frames]; 0: none.
    #[arg(long)]
    gpu_runs: Option<usize>,
    /// Write everything as one JSON line on stdout (the human report goes nowhere).
    #[arg(long)]
    json: bool,
    /// A graph input: NAME=FILE.npy (float32). Given for one input, give it for all.
    #[arg(long = "input", value_name = "NAME=FILE.npy")]
    inputs: Vec<String>,
    /// Camera frames for a BEV network (front/, rear/, left/, right/ PNGs).
    #[arg(long, default_value_os_t = default_input())]
    data: PathBuf,
    /// Frame name in --data (file stem).
    #[arg(long, default_value = "000000")]
    frame: String,
    /// Rig folder (homographies of a BEV network).
    #[arg(long, default_value_os_t = Rig::default_dir())]
    rig: PathBuf,
    /// Seed of random inputs.
    #[arg(long, default_value_t = 20261214)]
    seed: u64,
    /// Write the inputs used as DIR/<name>.npy.
    #[arg(long, value_name = "DIR")]
    write_inputs: Option<PathBuf>,
    /// Write the outputs of the last frame as DIR/<name>.npy.
    #[arg(long, value_name = "DIR")]
    output_dir: Option<PathBuf>,
    /// Slowest dispatches listed.
    #[arg(long, default_value_t = 12)]
    top: usize,
}

fn npy_inputs(specs: &[String], opts: &mut SessionOptions) -> Result<HashMap<String, Tensor>> {
    let mut feeds = HashMap::new();
    for spec in specs {
        let (name, file) = spec
            .split_once('=')
            .ok_or_else(|| Error::invalid(format!("--input {spec}"), "expected NAME=FILE.npy"))?;
        let t = npy::read(Path::new(file), false)?;
        opts.import
            .input_shapes
            .insert(name.to_string(), t.shape.clone());
        if feeds.insert(name.to_string(), t.to_tensor()).is_some() {
            return Err(Error::invalid(format!("--input {name}"), "given twice"));
        }
    }
    Ok(feeds)
}

/// [1, C, h, w] camera inputs and [4, 3, 3] homographies: the interface of BevNetwork.
/// Returns (C, h, w, f): the output grid is h/f x w/f (`f` from the `logits` shape).
fn bev_size(inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Option<(usize, usize, usize, usize)> {
    let shape = |n: &str| inputs.iter().find(|i| i.name == n).map(|i| i.shape.clone());
    if inputs.len() != 5 || shape(HOMOGRAPHIES)? != [4, 3, 3] {
        return None;
    }
    match shape("front")?.as_slice() {
        &[1, c, h, w] if CAMERAS.iter().all(|k| shape(k) == Some(vec![1, c, h, w])) => {
            let f = match outputs.first().map(|o| o.shape.as_slice()) {
                Some(&[1, _, oh, ow]) => grid_factor((h, w), (oh, ow)).unwrap_or(1),
                _ => 1,
            };
            Some((c, h, w, f))
        }
        _ => None,
    }
}

/// One real frame: each camera PNG -> classes -> network-grid crop/resize -> one-hot.
fn bev_inputs(
    args: &Args,
    c: usize,
    (h, w, f): (usize, usize, usize),
) -> Result<HashMap<String, Tensor>> {
    let palette = Palette::input_default()?;
    if palette.num_classes() != c {
        return Err(Error::invalid(
            "input palette",
            format!(
                "has {} classes, the network takes {c}",
                palette.num_classes()
            ),
        ));
    }
    let rig = Rig::load(&args.rig)?;
    let mut feeds = HashMap::new();
    let (mut classes, mut grid) = (Vec::new(), Vec::new());
    for cam in CAMERAS {
        let path = args.data.join(cam).join(format!("{}.png", args.frame));
        let img = read_rgb8(&path)?;
        palette.encode_classes(&img.data, &mut classes)?;
        CropResize::new(img.height, img.width, h, w)?.apply_into(&classes, &mut grid)?;
        let mut one_hot = vec![0.0f32; c * h * w];
        for (i, &k) in grid.iter().enumerate() {
            if (k as usize) < c {
                one_hot[k as usize * h * w + i] = 1.0;
            }
        }
        feeds.insert(cam.to_string(), Tensor::new(vec![1, c, h, w], one_hot)?);
    }
    // the homographies of the output grid (the cameras may be a multiple of it)
    let homs = BevNetwork::rig_homographies(&rig, (h / f, w / f))?;
    feeds.insert(HOMOGRAPHIES.to_string(), Tensor::new(vec![4, 3, 3], homs)?);
    Ok(feeds)
}

fn random_inputs(inputs: &[TensorInfo], seed: u64) -> Result<HashMap<String, Tensor>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut feeds = HashMap::new();
    for i in inputs {
        if i.dtype != DType::F32 {
            return Err(Error::invalid(
                format!("input `{}`", i.name),
                format!("is {}; give it with --input", i.dtype.name()),
            ));
        }
        let n: usize = i.shape.iter().product();
        let data = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        feeds.insert(i.name.clone(), Tensor::new(i.shape.clone(), data)?);
    }
    Ok(feeds)
}

fn write_npys(dir: &Path, named: &[(String, &Tensor)]) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    for (name, t) in named {
        let h = HostTensor::f32(t.shape.clone(), t.data.clone());
        npy::write(&dir.join(format!("{}.npy", npy::file_name(name))), &h)?;
    }
    Ok(())
}

fn mib(b: u64) -> f64 {
    b as f64 / 1048576.0
}

fn run(args: Args) -> Result<()> {
    let model = args.model.clone().unwrap_or_else(default_model);
    let mut opts = SessionOptions {
        no_autotune: args.no_autotune,
        ..Default::default()
    };
    let given = npy_inputs(&args.inputs, &mut opts)?;
    let t_load = std::time::Instant::now();
    let mut s = Session::load_with(&model, &opts)?;
    let load_ms = t_load.elapsed().as_secs_f64() * 1e3;
    let (feeds, source) = if !given.is_empty() {
        (given, "npy".to_string())
    } else if let Some((c, h, w, f)) = bev_size(s.inputs(), s.outputs()) {
        let src = format!(
            "BEV frame {}/*/{}.png one-hot + rig {} homographies",
            args.data.display(),
            args.frame,
            args.rig.display()
        );
        (bev_inputs(&args, c, (h, w, f))?, src)
    } else {
        (
            random_inputs(s.inputs(), args.seed)?,
            format!("uniform [-1, 1) seed {}", args.seed),
        )
    };
    if let Some(dir) = &args.write_inputs {
        let named: Vec<(String, &Tensor)> = feeds.iter().map(|(k, v)| (k.clone(), v)).collect();
        write_npys(dir, &named)?;
    }
    let mut frame = bench::Frame::new(&s, &feeds)?;
    let wall = bench::bench_frames(&mut s, &mut frame, args.warmup, args.frames)?;
    if let Some(dir) = &args.output_dir {
        let named: Vec<(String, &Tensor)> = s
            .outputs()
            .iter()
            .zip(frame.outputs())
            .map(|(o, t)| (o.name.clone(), t))
            .collect();
        write_npys(dir, &named)?;
    }
    let gpu = match args.gpu_runs.unwrap_or(args.frames) {
        0 => bench::Stats::from_samples(vec![]),
        n => bench::bench_gpu(&s, n)?,
    };
    let prof = match args.profile_runs {
        0 => bench::Profile::default(),
        n => bench::profile(&s, n)?,
    };
    let r = s.report();
    let fps = 1e3 / wall.median_ms;
    if args.json {
        let ops: Vec<_> = prof
            .ops
            .iter()
            .map(
                |o| json!({"op": o.op, "count": o.count, "total_ms": o.total_ms, "share": o.share}),
            )
            .collect();
        let top: Vec<_> = prof
            .dispatches
            .iter()
            .take(args.top)
            .map(|d| json!({"node": d.node, "kernel": d.kernel, "op": d.op, "ms": d.ms, "workgroups": d.workgroups}))
            .collect();
        let line = json!({
            "model": model.display().to_string(),
            "adapter": s.context().describe(),
            "inputs": source,
            "load_ms": load_ms,
            "autotune_cache": r.autotune_cache.as_ref().map(|p| p.display().to_string()),
            "autotune_entries": r.autotune_entries,
            "runs": args.frames,
            "warmup": args.warmup,
            "median_ms": wall.median_ms,
            "p90_ms": wall.p90_ms,
            "mean_ms": wall.mean_ms,
            "min_ms": wall.min_ms,
            "frames_per_s": fps,
            "frame_ms": wall.samples_ms,
            "gpu_median_ms": gpu.median_ms,
            "gpu_p90_ms": gpu.p90_ms,
            "gpu_ms": gpu.samples_ms,
            "dispatches": r.dispatches,
            "fusions": format!("{:?}", r.fusions),
            "graph_ops": r.ops,
            "peak_activation_bytes": r.peak_activation_bytes,
            "naive_activation_bytes": r.naive_activation_bytes,
            "constant_bytes": r.constant_bytes,
            "peak_gpu_bytes": r.peak_activation_bytes + r.constant_bytes,
            "profile_runs": prof.runs,
            "profile_total_ms": prof.total_ms,
            "ops": ops,
            "top_dispatches": top,
        });
        println!("{line}");
        return Ok(());
    }
    println!("model    {}", model.display());
    println!("adapter  {}", s.context().describe());
    println!("inputs   {source}");
    println!(
        "load     {load_ms:.0} ms; {} dispatches; {} pipelines; {} frames after {} warm-up",
        r.dispatches,
        s.context().pipelines_created(),
        args.frames,
        args.warmup
    );
    match &r.autotune_cache {
        Some(p) => println!(
            "autotune {} entries in {} (compile {:.0} ms)",
            r.autotune_entries,
            p.display(),
            r.compile_ms
        ),
        None => println!("autotune off (compile {:.0} ms)", r.compile_ms),
    }
    println!(
        "frame    median {:.2} ms, p90 {:.2} ms, min {:.2} ms (upload + run + read-back); {fps:.2} frames/s",
        wall.median_ms, wall.p90_ms, wall.min_ms
    );
    println!(
        "GPU      median {:.2} ms, p90 {:.2} ms (timestamps, one pass)",
        gpu.median_ms, gpu.p90_ms
    );
    println!("fusions  {:?}", r.fusions);
    println!(
        "memory   {:.2} MiB peak GPU = {:.2} MiB activations (liveness reuse; {:.2} MiB without) + {:.2} MiB constants",
        mib(r.peak_activation_bytes + r.constant_bytes),
        mib(r.peak_activation_bytes),
        mib(r.naive_activation_bytes),
        mib(r.constant_bytes)
    );
    println!(
        "\nper-op GPU time (median of {} profiled runs, one pass per dispatch, total {:.2} ms)",
        prof.runs, prof.total_ms
    );
    println!(
        "{:<28} {:>6} {:>10} {:>7}",
        "op", "count", "total ms", "share"
    );
    for o in &prof.ops {
        println!(
            "{:<28} {:>6} {:>10.3} {:>6.1}%",
            o.op,
            o.count,
            o.total_ms,
            100.0 * o.share
        );
    }
    println!("\nslowest dispatches");
    for d in prof.dispatches.iter().take(args.top) {
        println!(
            "{:>9.3} ms  {}  [{}]  workgroups {:?}",
            d.ms, d.node, d.kernel, d.workgroups
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    env_logger::init();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
