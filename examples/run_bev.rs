//! Segmented camera frames -> semantic BEV maps with the shipped network (docs/run_bev.md).
//!
//!   cargo run --release --example run_bev                 # examples/data -> ./bev_out/
//!   cargo run --release --example run_bev -- --input DIR --out DIR [--force] [--json] ...
//!   cargo run --release --example run_bev -- --input DIR --out DIR --shard K/N [--resume]
//!   cargo run --release --example run_bev -- --rgb --input DIR [--segmenter FILE] [--class-map FILE]
//!   cargo run --release --example run_bev -- --input DIR --out DIR --strict-palette
//!
//! Exit status: 0 when every frame was written, 2 when some frame was skipped (each is named
//! on stderr and in OUT/summary.json), 1 when the run could not start.

use std::path::PathBuf;
use std::process::ExitCode;

use bevrt::bev::geometry::parse_size;
use bevrt::bev::Rig;
use bevrt::pipeline::run::RgbOptions;
use bevrt::pipeline::segmenter::{default_class_map, default_segmenter};
use bevrt::pipeline::{
    choose_model, default_input, run, CameraInput, Log, OutputOptions, RunOptions, Shard,
};
use clap::Parser;

#[derive(Parser, Debug)]
#[command(
    about = "Run the BEV network on a Cam2BEV-layout set of segmented camera images",
    long_about = "Run the BEV network on a Cam2BEV-layout set of segmented camera images \
        (front/, rear/, left/, right/, optional bev+occlusion/ labels) and write per frame the \
        BEV class map (BEV palette PNG) and a panel, plus metrics.json when labels exist.\n\n\
        Exit status: 0 all frames written, 2 some frames skipped (named on stderr), 1 error."
)]
struct Args {
    /// Input set (front/, rear/, left/, right/, optional bev+occlusion/). Never written.
    #[arg(long, default_value_os_t = default_input())]
    input: PathBuf,
    /// Rig folder (front.yaml, rear.yaml, left.yaml, right.yaml, drone.yaml).
    #[arg(long, default_value_os_t = Rig::default_dir())]
    rig: PathBuf,
    /// BEV network (ONNX); its `logits` shape fixes the network grid, its camera inputs may be a
    /// whole multiple of it [default: weights/bev_unetxst.onnx; with --rgb
    /// weights/bev_unetxst_rgb.onnx, the network fine-tuned on the segmenter's output].
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Output folder [default: ./bev_out, replaced when it holds only an earlier run's outputs].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write into an existing output folder that is not empty.
    #[arg(long)]
    force: bool,
    /// Skip the panel PNGs (only BEV class maps and metrics).
    #[arg(long)]
    no_panels: bool,
    /// IPM (homography) baseline only; no network.
    #[arg(long)]
    ipm: bool,
    /// Network grid HxW of an --ipm run (a model fixes its own).
    #[arg(long, value_name = "HxW")]
    size: Option<String>,
    /// Match numeric file stems (timestamps, ms) across cameras within T ms.
    #[arg(long, value_name = "T")]
    sync_tolerance_ms: Option<f64>,
    /// Worker threads per CPU stage (0 = one per core, at most 8).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Process only the first N frames.
    #[arg(long, value_name = "N")]
    limit: Option<usize>,
    /// Print the summary as one JSON line on stdout.
    #[arg(long)]
    json: bool,
    /// No progress bar and no warnings (errors and the summary still print).
    #[arg(long, short)]
    quiet: bool,
    /// Camera frames are RGB photos (in <camera>-rgb/ when present, else <camera>/): segment
    /// each with --segmenter first, map its classes with --class-map, then run the BEV network.
    #[arg(long)]
    rgb: bool,
    /// Segmenter of an --rgb run (ONNX, input [1, 3, H, W] RGB, output logits [1, C, h, w]).
    #[arg(long, value_name = "FILE", default_value_os_t = default_segmenter(), requires = "rgb")]
    segmenter: PathBuf,
    /// Segmenter class -> input class CSV of an --rgb run
    /// (segmenter_index,segmenter_class,input_index,input_class).
    #[arg(long, value_name = "FILE", default_value_os_t = default_class_map(), requires = "rgb")]
    class_map: PathBuf,
    /// What the segmenter hands the BEV network: one_hot (its argmax) or probabilities (its
    /// softmax) [default: the model's metadata file <model>.json, key "camera_input"; one_hot
    /// without one].
    #[arg(long, value_name = "KIND", value_parser = CameraInput::from_arg, requires = "rgb")]
    camera_input: Option<CameraInput>,
    /// Process only shard K of N: the frames whose stem's FNV-1a 64 hash is K modulo N
    /// (docs/scale_out.md). Writes per-frame records to OUT/frames/.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Keep the frames whose outputs in --out are complete (record, decodable PNGs of the
    /// right size) and redo the rest; writes into its own earlier run's folder without --force.
    #[arg(long)]
    resume: bool,
    /// Frames the network runs at once, each on its own GPU queue (0 = 2 from 16 frames on,
    /// else 1); outputs do not depend on it.
    #[arg(long, value_name = "N", default_value_t = 0)]
    in_flight: usize,
    /// Camera and label colours within this RGB distance (Euclidean, 0-255 per channel) of a
    /// palette colour take the nearest one's class and are counted (JPEG / resampling noise);
    /// 0 = exact colours only.
    #[arg(long, value_name = "D", default_value_t = bevrt::bev::palette::DEFAULT_TOLERANCE)]
    palette_tolerance: f64,
    /// Refuse colours that are not exactly palette colours: their frame is skipped and named
    /// (exit status 2) instead of snapped to the nearest palette colour.
    #[arg(long, conflicts_with = "palette_tolerance")]
    strict_palette: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let ipm_size = match args.size.as_deref().map(parse_size).transpose() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let shard = match args.shard.as_deref().map(Shard::parse).transpose() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let opts = RunOptions {
        input: args.input.clone(),
        rig: args.rig.clone(),
        model: (!args.ipm).then(|| choose_model(args.model.as_deref(), args.rgb)),
        output: Some(OutputOptions {
            dir: args.out.clone().unwrap_or_else(|| PathBuf::from("bev_out")),
            force: args.force,
            replace_own: args.out.is_none(),
            panels: !args.no_panels,
        }),
        sync_tolerance_ms: args.sync_tolerance_ms,
        threads: args.threads,
        ipm_size,
        progress: !args.quiet,
        log: if args.quiet { Log::Errors } else { Log::All },
        limit: args.limit,
        rgb: args.rgb.then(|| RgbOptions {
            segmenter: args.segmenter.clone(),
            class_map: args.class_map.clone(),
            camera_input: args.camera_input,
        }),
        score_segmenter: false,
        shard,
        resume: args.resume,
        in_flight: args.in_flight,
        palette_tolerance: args.palette_tolerance,
        strict_palette: args.strict_palette,
    };
    match run(&opts) {
        Ok(report) => {
            report.print_summary("run_bev", args.json);
            if report.ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
