//! Network vs IPM baseline on one labelled split: a per-class IoU table for both.
//!
//!   cargo run --release --example evaluate -- --data DIR --model FILE [--json]
//!   cargo run --release --example evaluate -- --data DIR --model FILE --rgb [--segmenter FILE] [--class-map FILE] [--camera-input KIND] [--json]
//!
//! DIR holds front/, rear/, left/, right/, bev+occlusion/ (one split of make_dataset). One
//! confusion matrix per model summed over the split, IoU_c = TP / (TP + FP + FN), scored on
//! the network's output grid. With --json the last stdout line is
//! `{"frames": N, "network": {"miou": .., "iou": {..}}, "ipm": {..}, "ms_per_frame": ..}`.
//!
//! --rgb: the cameras are the split's photos (`<camera>-rgb/`, as make_dataset --rgb writes
//! them), segmented first as `run_bev --rgb` does; the report is the same, and the JSON adds
//! `"segmenter": {"miou": .., "iou": {..}, "pixel_accuracy": ..}`, the segmenter's pixel scores
//! against the split's class images (`<camera>/`), and `"camera_input"`: what the segmenter
//! handed the network (the model's metadata `<model>.json` key "camera_input" decides:
//! "probabilities" = its softmax, else the one-hot of its argmax; --camera-input overrides).

use std::path::PathBuf;
use std::process::ExitCode;

use bevrt::bev::Rig;
use bevrt::pipeline::run::RgbOptions;
use bevrt::pipeline::segmenter::{default_class_map, default_segmenter};
use bevrt::pipeline::{choose_model, evaluate, CameraInput, EvalOptions};
use clap::Parser;

#[derive(Parser, Debug)]
#[command(about = "Per-class IoU of the BEV network and the IPM baseline on one labelled split")]
struct Args {
    /// Split folder: front/, rear/, left/, right/, bev+occlusion/.
    #[arg(long)]
    data: PathBuf,
    /// BEV network (ONNX) [default: weights/bev_unetxst.onnx; with --rgb
    /// weights/bev_unetxst_rgb.onnx, the network fine-tuned on the segmenter's output].
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Rig folder.
    #[arg(long, default_value_os_t = Rig::default_dir())]
    rig: PathBuf,
    /// Worker threads per CPU stage (0 = one per core, at most 8).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Score from the split's RGB photos (<camera>-rgb/) through --segmenter instead of its
    /// class images; the segmenter's own pixel mIoU is reported too.
    #[arg(long)]
    rgb: bool,
    /// Segmenter of an --rgb evaluation (ONNX, input [1, 3, H, W] RGB, logits [1, C, h, w]).
    #[arg(long, value_name = "FILE", default_value_os_t = default_segmenter(), requires = "rgb")]
    segmenter: PathBuf,
    /// Segmenter class -> input class CSV of an --rgb evaluation.
    #[arg(long, value_name = "FILE", default_value_os_t = default_class_map(), requires = "rgb")]
    class_map: PathBuf,
    /// What the segmenter hands the BEV network: one_hot (its argmax) or probabilities (its
    /// softmax) [default: the model's metadata file <model>.json, key "camera_input"; one_hot
    /// without one].
    #[arg(long, value_name = "KIND", value_parser = CameraInput::from_arg, requires = "rgb")]
    camera_input: Option<CameraInput>,
    /// Print the result as one JSON object on the last stdout line.
    #[arg(long)]
    json: bool,
    /// No progress bar and no warnings.
    #[arg(long, short)]
    quiet: bool,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let model = choose_model(a.model.as_deref(), a.rgb);
    let mut opts = EvalOptions::new(&a.data, &model);
    opts.rig = a.rig.clone();
    opts.threads = a.threads;
    opts.progress = !a.quiet;
    opts.log = !a.quiet;
    opts.rgb = a.rgb.then(|| RgbOptions {
        segmenter: a.segmenter.clone(),
        class_map: a.class_map.clone(),
        camera_input: a.camera_input,
    });
    match evaluate(&opts) {
        Ok(r) => {
            println!("{}", r.table());
            println!(
                "{} frames, network {:.1} ms per frame ({}x{} grid, cameras {}x{}), {}",
                r.frames(),
                r.ms_per_frame(),
                r.run.size.0,
                r.run.size.1,
                r.run.input_size.0,
                r.run.input_size.1,
                model.display()
            );
            if a.json {
                println!("{}", r.json());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
