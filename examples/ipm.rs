//! Classic IPM (homography) baseline and the rig's homographies.
//!
//!   cargo run --release --example ipm -- --rig DIR --print-homographies [--size HxW]
//!   cargo run --release --example ipm -- --rig DIR --input SETDIR --out DIR [--force]

use std::path::PathBuf;
use std::process::ExitCode;

use bevrt::bev::geometry::{parse_size, RigGeometry};
use bevrt::bev::ipm::run_set;
use bevrt::bev::Rig;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(about = "Cam2BEV rig homographies and the classic IPM (homography) BEV baseline")]
struct Args {
    /// Rig folder (front.yaml, rear.yaml, left.yaml, right.yaml, drone.yaml, ...).
    #[arg(long, default_value_os_t = Rig::default_dir())]
    rig: PathBuf,
    /// Print {"cameras": {NAME: {"image_to_bev": .., "bev_to_camera_normalized": ..}}} and exit.
    #[arg(long)]
    print_homographies: bool,
    /// Network size HxW: for bev_to_camera_normalized, and with --input the output grid
    /// (the BEV cropped to h/w and resized). Default: the drone's native BEV size.
    #[arg(long)]
    size: Option<String>,
    /// A Cam2BEV-layout set (front/, rear/, left/, right/ with the same file names).
    #[arg(long, requires = "out")]
    input: Option<PathBuf>,
    /// Output folder for one BEV PNG (BEV palette colours) per frame.
    #[arg(long, requires = "input")]
    out: Option<PathBuf>,
    /// Write into a non-empty --out.
    #[arg(long)]
    force: bool,
    /// Run the baseline on the CPU instead of the GPU (same output).
    #[arg(long)]
    cpu: bool,
    /// Match numeric file names (timestamps, ms) across cameras within this tolerance.
    #[arg(long)]
    sync_tolerance_ms: Option<f64>,
}

fn run(args: &Args) -> bevrt::Result<()> {
    let rig = Rig::load(&args.rig)?;
    let size = args.size.as_deref().map(parse_size).transpose()?;
    if args.print_homographies {
        println!("{}", RigGeometry::new(&rig, size)?.homographies_json());
        return Ok(());
    }
    let (Some(input), Some(out)) = (&args.input, &args.out) else {
        return Err(bevrt::Error::invalid(
            "ipm",
            "nothing to do: pass --print-homographies, or --input SETDIR --out DIR",
        ));
    };
    let report = run_set(
        &rig,
        input,
        out,
        size,
        args.force,
        args.sync_tolerance_ms,
        !args.cpu,
    )?;
    for p in &report.problems {
        eprintln!("warning: {p}");
    }
    eprintln!(
        "{} BEV maps written to {}",
        report.written.len(),
        out.display()
    );
    if report.failed_frames > 0 {
        return Err(bevrt::Error::invalid(
            "ipm",
            format!("{} frame(s) failed", report.failed_frames),
        ));
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
