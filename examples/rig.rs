//! Rig folders from CARLA camera definitions (docs/geometry.md, "CARLA rigs").
//!
//!   cargo run --release --example rig -- --from-carla FILE.json --out DIR
//!
//! FILE.json: {"front": {"x", "y", "z", "roll", "pitch", "yaw", "fov", "image_size_x",
//! "image_size_y"}, "rear": .., "left": .., "right": .., "drone": ..} in CARLA's vehicle frame
//! and angle conventions; DIR gets front, rear, left, right and drone .yaml in the format of
//! rigs/, checked by loading it back as a rig.

use std::path::PathBuf;
use std::process::ExitCode;

use bevrt::bev::carla::convert_file;
use bevrt::bev::geometry::BevGrid;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(about = "Write a rig folder (rigs/ format) from CARLA camera definitions")]
struct Args {
    /// CARLA camera definitions: a JSON object with entries front, rear, left, right, drone.
    #[arg(long)]
    from_carla: PathBuf,
    /// Output rig folder (created; its five .yaml files are replaced).
    #[arg(long)]
    out: PathBuf,
}

fn run(args: &Args) -> bevrt::Result<()> {
    let rig = convert_file(&args.from_carla, &args.out)?;
    let g = BevGrid::from_drone(&rig.drone);
    for c in rig.cameras.iter().chain(std::iter::once(&rig.drone)) {
        println!(
            "{:<6} {}x{}  fx=fy={:.4}  yaw {} pitch {} roll {}  at ({}, {}, {}) m",
            c.name,
            (2.0 * c.px).round(),
            (2.0 * c.py).round(),
            c.fx,
            c.yaw,
            c.pitch,
            c.roll,
            c.x_cam,
            c.y_cam,
            c.z_cam
        );
    }
    println!(
        "wrote {}: BEV grid {}x{} ({:.2} m x {:.2} m)",
        args.out.display(),
        g.height,
        g.width,
        g.extent_x,
        g.extent_y
    );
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
