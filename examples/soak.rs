//! Soak (issue 18, docs/reliability.md "Soak"): many frames through one `Session`, or through
//! one `run_bev` run, sampling host RSS, the GPU context's counters (buffers and pipelines
//! created) and frame times, then checking that after warm-up RSS grew by at most 1 MiB and no
//! buffer or pipeline was created. Prints one JSON line; exit status 1 when a check fails.
//!
//!   cargo run --release --example soak -- session --model FILE --frames 10000
//!   cargo run --release --example soak -- run-bev --set DIR --model FILE --frames 10000 --work DIR
//!
//! `session` feeds the model's inputs with fixed pseudo-random values (the same every run).
//! `run-bev` loops the set: WORK/looped/<camera>/<n>.png are links to the set's frames, one
//! complete frame per n, so that one `pipeline::run` (one network, one worker pipeline) sees
//! `--frames` frames; progress and frame rates come from the BEV maps appearing in WORK/out/bev.
//! scripts/soak.sh runs both on a generated set.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use bevrt::bev::frames::{discover, LABEL_DIR};
use bevrt::bev::rig::STANDARD_CAMERAS;
use bevrt::internals::gpu::Context;
use bevrt::pipeline::{run, Log, OutputOptions, RunOptions};
use bevrt::session::Session;
use bevrt::tensor::Tensor;
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(about = "Soak: RSS, GPU buffers / pipelines created and frame times over many frames")]
struct Args {
    #[command(subcommand)]
    what: What,
    /// Frames (session runs, or run_bev frames).
    #[arg(long, global = true, default_value_t = 10_000)]
    frames: usize,
    /// Frames of warm-up: the baseline of the checks is taken after them.
    #[arg(long, global = true, default_value_t = 200)]
    warmup: usize,
    /// Where the samples go (one JSON object per line).
    #[arg(long, global = true)]
    samples: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum What {
    /// Runs of one Session of MODEL.
    Session {
        #[arg(long)]
        model: PathBuf,
    },
    /// One run_bev run (pipeline::run) over SET looped to --frames frames.
    RunBev {
        #[arg(long)]
        set: PathBuf,
        #[arg(long)]
        model: PathBuf,
        /// A folder for the looped set and the outputs (created; must not exist).
        #[arg(long)]
        work: PathBuf,
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
}

/// One sample: frames done, seconds since start, RSS, the context's counters.
#[derive(Clone, Copy, Debug)]
struct Sample {
    frames: usize,
    seconds: f64,
    rss_kib: u64,
    buffers: usize,
    pipelines: usize,
}

impl Sample {
    fn take(frames: usize, start: Instant, ctx: &Context) -> Sample {
        Sample {
            frames,
            seconds: start.elapsed().as_secs_f64(),
            rss_kib: rss_kib(),
            buffers: ctx.buffers_allocated(),
            pipelines: ctx.pipelines_created(),
        }
    }

    fn json(&self) -> String {
        format!(
            "{{\"frames\": {}, \"seconds\": {:.3}, \"rss_kib\": {}, \"buffers_created\": {}, \"pipelines_created\": {}}}",
            self.frames, self.seconds, self.rss_kib, self.buffers, self.pipelines
        )
    }
}

/// VmRSS of this process in KiB (0 where /proc is missing).
fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

/// Deterministic inputs for every declared input of `s` (SplitMix64 -> [-1, 1)).
fn inputs(s: &Session) -> Result<HashMap<String, Tensor>, String> {
    let mut state: u64 = 18;
    let mut next = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    };
    s.inputs()
        .iter()
        .map(|i| {
            if i.host || i.dims.iter().any(Option::is_none) {
                return Err(format!(
                    "input `{}`: the soak needs a static model with float inputs",
                    i.name
                ));
            }
            let mut t = Tensor::zeros(&i.shape);
            t.data.iter_mut().for_each(|v| *v = next());
            Ok((i.name.clone(), t))
        })
        .collect()
}

/// The soak's verdict over the samples taken while frames ran, the one taken after the run
/// (run-bev: the pipeline's buffers are freed by then, so it counts for the GPU counters but not
/// for RSS) and the frame times (ms) of the frames after warm-up.
fn verdict(
    samples: &[Sample],
    after: Option<Sample>,
    warmup: usize,
    times_ms: &[f64],
) -> (String, bool) {
    let base = samples
        .iter()
        .find(|s| s.frames >= warmup)
        .or(samples.first())
        .copied();
    let (Some(base), Some(in_run)) = (base, samples.last().copied()) else {
        return ("{\"error\": \"no samples\"}".into(), false);
    };
    let last = after.unwrap_or(in_run);
    let rss_growth = in_run.rss_kib as i64 - base.rss_kib as i64;
    let peak = samples
        .iter()
        .filter(|s| s.frames >= base.frames)
        .map(|s| s.rss_kib)
        .max()
        .unwrap_or(0);
    let buffers = last.buffers - base.buffers;
    let pipelines = last.pipelines - base.pipelines;
    // Drift: median frame time of the last tenth against the first tenth after warm-up.
    let tenth = (times_ms.len() / 10).max(1);
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let first = median(&times_ms[..tenth.min(times_ms.len())]);
    let tail = median(&times_ms[times_ms.len().saturating_sub(tenth)..]);
    let ok = rss_growth <= 1024 && buffers == 0 && pipelines == 0;
    (
        format!(
            "{{\"frames\": {}, \"warmup\": {}, \"seconds\": {:.1}, \"rss_kib_after_warmup\": {}, \"rss_kib_end_of_frames\": {}, \"rss_kib_after_run\": {}, \"rss_kib_peak_after_warmup\": {}, \"rss_growth_kib\": {rss_growth}, \"buffers_created_after_warmup\": {buffers}, \"pipelines_created_after_warmup\": {pipelines}, \"buffers_total\": {}, \"pipelines_total\": {}, \"frame_ms_first_tenth\": {first:.3}, \"frame_ms_last_tenth\": {tail:.3}, \"drift_percent\": {:.2}, \"ok\": {ok}}}",
            last.frames,
            base.frames,
            last.seconds,
            base.rss_kib,
            in_run.rss_kib,
            last.rss_kib,
            peak,
            last.buffers,
            last.pipelines,
            (tail / first - 1.0) * 100.0
        ),
        ok,
    )
}

/// The samples taken while frames ran, one taken after the run, the frame times (ms).
type Soaked = (Vec<Sample>, Option<Sample>, Vec<f64>);

fn soak_session(model: &Path, args: &Args) -> Result<Soaked, String> {
    let mut s = Session::load(model).map_err(|e| e.to_string())?;
    let ctx = s.context().clone();
    let x = inputs(&s)?;
    let start = Instant::now();
    let mut samples = vec![Sample::take(0, start, &ctx)];
    let mut times = Vec::with_capacity(args.frames);
    let every = (args.frames / 200).max(1);
    let mut first: Option<HashMap<String, Tensor>> = None;
    for n in 1..=args.frames {
        let t = Instant::now();
        let out = s.run(&x).map_err(|e| format!("run {n}: {e}"))?;
        if n > args.warmup {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        // Every run must give the first run's outputs, bit for bit.
        match &first {
            None => first = Some(out),
            Some(f) => {
                for (k, v) in f {
                    if out[k]
                        .data
                        .iter()
                        .zip(&v.data)
                        .any(|(a, b)| a.to_bits() != b.to_bits())
                    {
                        return Err(format!("run {n}: output `{k}` differs from run 1"));
                    }
                }
            }
        }
        if n % every == 0 || n == args.warmup {
            samples.push(Sample::take(n, start, &ctx));
        }
    }
    Ok((samples, None, times))
}

/// WORK/looped: `frames` frames, frame n linking to the set's frame n mod len.
fn loop_set(set: &Path, work: &Path, frames: usize) -> Result<PathBuf, String> {
    let fs = discover(set, &STANDARD_CAMERAS, None).map_err(|e| e.to_string())?;
    let looped = work.join("looped");
    for dir in STANDARD_CAMERAS.iter().copied().chain([LABEL_DIR]) {
        std::fs::create_dir_all(looped.join(dir)).map_err(|e| e.to_string())?;
    }
    for n in 0..frames {
        let f = &fs.frames[n % fs.frames.len()];
        let name = format!("{n:06}.png");
        let mut links: Vec<(PathBuf, &str)> = f
            .camera_paths
            .iter()
            .zip(STANDARD_CAMERAS)
            .map(|(p, c)| (p.clone(), c))
            .collect();
        if let Some(l) = &f.label {
            links.push((l.clone(), LABEL_DIR));
        }
        for (src, dir) in links {
            let src = std::fs::canonicalize(&src).map_err(|e| e.to_string())?;
            std::os::unix::fs::symlink(&src, looped.join(dir).join(&name))
                .map_err(|e| format!("{}: {e}", looped.join(dir).display()))?;
        }
    }
    Ok(looped)
}

fn soak_run_bev(
    set: &Path,
    model: &Path,
    work: &Path,
    threads: usize,
    args: &Args,
) -> Result<Soaked, String> {
    if work.exists() {
        return Err(format!("{}: exists; give a new folder", work.display()));
    }
    let looped = loop_set(set, work, args.frames)?;
    let out = work.join("out");
    let mut o = RunOptions::new(&looped);
    o.model = Some(model.to_path_buf());
    o.threads = threads;
    o.log = Log::Errors;
    o.output = Some(OutputOptions {
        dir: out.clone(),
        force: false,
        replace_own: false,
        panels: false,
    });
    let ctx = Context::shared().map_err(|e| e.to_string())?;
    let done = Arc::new(AtomicBool::new(false));
    let start = Instant::now();
    // Sampler: the BEV maps written so far (atomic renames into out/bev) give the progress.
    let sampler = {
        let (done, ctx, bev) = (done.clone(), ctx.clone(), out.join("bev"));
        std::thread::spawn(move || {
            let mut samples = Vec::new();
            loop {
                let finished = done.load(Ordering::Relaxed);
                let frames = std::fs::read_dir(&bev)
                    .map(|d| {
                        d.filter(|e| {
                            e.as_ref().is_ok_and(|e| {
                                let n = e.file_name();
                                let n = n.to_string_lossy();
                                n.ends_with(".png") && !n.starts_with('.')
                            })
                        })
                        .count()
                    })
                    .unwrap_or(0);
                samples.push(Sample::take(frames, start, &ctx));
                if finished {
                    return samples;
                }
                std::thread::sleep(Duration::from_secs(2));
            }
        })
    };
    let report = run(&o);
    done.store(true, Ordering::Relaxed);
    let mut samples = sampler.join().map_err(|_| "sampler panicked".to_string())?;
    let after = samples.pop();
    let report = report.map_err(|e| e.to_string())?;
    if !report.ok() {
        return Err(format!(
            "{} frames failed: {:?}",
            report.failed.len(),
            report.failed
        ));
    }
    // Per-frame times from the sampler windows (ms per frame in each window after warm-up).
    let times: Vec<f64> = samples
        .windows(2)
        .filter(|w| w[0].frames >= args.warmup && w[1].frames > w[0].frames)
        .map(|w| (w[1].seconds - w[0].seconds) * 1e3 / (w[1].frames - w[0].frames) as f64)
        .collect();
    Ok((samples, after, times))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let res = match &args.what {
        What::Session { model } => soak_session(model, &args),
        What::RunBev {
            set,
            model,
            work,
            threads,
        } => soak_run_bev(set, model, work, *threads, &args),
    };
    let (samples, after, times) = match res {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    if let Some(p) = &args.samples {
        let lines: Vec<String> = samples.iter().chain(&after).map(Sample::json).collect();
        if let Err(e) = std::fs::write(p, lines.join("\n") + "\n") {
            eprintln!("error: {}: {e}", p.display());
            return ExitCode::from(1);
        }
    }
    let (line, ok) = verdict(&samples, after, args.warmup, &times);
    println!("{line}");
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
