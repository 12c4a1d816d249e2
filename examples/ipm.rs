//! Classic IPM (homography) baseline and the rig's homographies.
//!
//!   cargo run --release --example ipm -- --rig DIR --print-homographies [--size HxW]
//!   cargo run --release --example ipm -- --rig DIR --input SETDIR --out DIR [--force]

use std::path::PathBuf;
use std::process::ExitCode;

use bevrt::bev::geometry::{parse_size, RigGeometry};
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
    /// Network size HxW for bev_to_camera_normalized (default: the drone's native BEV size).
    #[arg(long)]
    size: Option<String>,
}

fn run(args: &Args) -> bevrt::Result<()> {
    let rig = Rig::load(&args.rig)?;
    let size = args.size.as_deref().map(parse_size).transpose()?;
    if args.print_homographies {
        println!("{}", RigGeometry::new(&rig, size)?.homographies_json());
        return Ok(());
    }
    Err(bevrt::Error::invalid(
        "ipm",
        "nothing to do: pass --print-homographies",
    ))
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
