//! Generates a synthetic multi-camera dataset in the Cam2BEV layout (docs/dataset.md):
//!
//!     cargo run --release --example make_dataset -- --out DIR --frames N --seed S [--rig DIR] [--split a,b,c]

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use bevrt::bev::rig::Rig;
use bevrt::synth::dataset::{parse_split, SPLITS};
use bevrt::synth::{write_dataset, Class, DatasetOptions, Renderer};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Parser, Debug)]
#[command(about = "Generate a synthetic multi-camera BEV dataset in the Cam2BEV layout")]
struct Args {
    /// Output folder: receives {train,val,test}/{front,rear,left,right,bev+occlusion}/*.png.
    #[arg(long)]
    out: PathBuf,
    /// Number of frames (at least 1).
    #[arg(long)]
    frames: u64,
    /// Seed: the same arguments give bit-identical files.
    #[arg(long)]
    seed: u64,
    /// Camera rig folder (default: the shipped Cam2BEV 1_FRLR rig).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Train, val and test shares.
    #[arg(long, default_value = "0.8,0.1,0.1")]
    split: String,
    /// Allow writing into a non-empty --out (its train/val/test folders are replaced).
    #[arg(long)]
    force: bool,
    /// Also write photo-like renders of the cameras to <camera>-rgb/ (same file names).
    #[arg(long)]
    rgb: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

fn run(args: Args) -> bevrt::Result<()> {
    let split = parse_split(&args.split)?;
    let rig_dir = args.rig.clone().unwrap_or_else(Rig::default_dir);
    let rig = Rig::load(&rig_dir)?;
    let renderer = Renderer::new(&rig)?;
    let opts = DatasetOptions {
        out: args.out.clone(),
        frames: args.frames,
        seed: args.seed,
        split,
        force: args.force,
        rgb: args.rgb,
    };
    let bar = ProgressBar::new(args.frames);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames  {per_sec}  eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let summary = write_dataset(&renderer, &opts, || bar.inc(1))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let shares = summary.class_shares();
    if args.json {
        let classes: serde_json::Map<String, serde_json::Value> = Class::ALL
            .iter()
            .map(|c| (c.name().to_string(), serde_json::json!(shares[c.index()])))
            .collect();
        let splits: serde_json::Map<String, serde_json::Value> = SPLITS
            .iter()
            .zip(summary.counts)
            .map(|(s, n)| (s.to_string(), serde_json::json!(n)))
            .collect();
        let doc = serde_json::json!({
            "out": args.out.display().to_string(),
            "rig": rig_dir.display().to_string(),
            "frames": args.frames,
            "seed": args.seed,
            "splits": splits,
            "seconds": secs,
            "frames_per_second": args.frames as f64 / secs,
            "class_shares": classes,
        });
        println!("{doc:#}");
    } else {
        println!(
            "wrote {} frames to {} (train {}, val {}, test {}) in {:.1} s ({:.2} frames/s)",
            args.frames,
            args.out.display(),
            summary.counts[0],
            summary.counts[1],
            summary.counts[2],
            secs,
            args.frames as f64 / secs
        );
        println!("BEV label class shares:");
        for c in Class::ALL {
            println!("  {:<12} {:>8.3} %", c.name(), 100.0 * shares[c.index()]);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("make_dataset: error: {e}");
            ExitCode::FAILURE
        }
    }
}
