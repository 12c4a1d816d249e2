//! A run of the frame engine shared by run_bev and evaluate, as four stages:
//!
//! 1. validate (`validate`): rig, palettes, cameras, segmenter, frame discovery, model;
//!    anything wrong stops the run before a file is written;
//! 2. the output folder ([`super::outdir`]): prepared (or refused) before the first frame;
//! 3. the worker pipeline (`workers`): decode workers -> network stage -> encode
//!    workers, frames in recycled buffers;
//! 4. the report ([`super::report`]): what each frame came to, the summaries and the report
//!    files.
//!
//! A frame that cannot be used is given up as a typed [`FrameError`] (frame, [`Stage`], why)
//! and every other frame is still processed.

use std::path::{Path, PathBuf};

use super::encode::Outputs;
use super::network::{BevNetwork, CameraInput};
use super::outdir::{OutputDir, Prepare};
use super::panel::{Panel, PanelLayout};
use super::records::{png_complete, FrameRecord, RECORDS_DIR};
use super::report::{self, ReportContext};
use super::shard::Shard;
use super::validate::{self, Setup, Validated};
use super::workers::{self, Progress, Work};
use crate::bev::frames::{Frame, LABEL_DIR};
use crate::bev::rig::Rig;
use crate::Result;

pub use super::encode::argmax_into;
pub use super::report::{FrameError, FrameErrorKind, RunReport, Stage};

/// The network size used by an IPM-only run when none is given (the notes' network size).
pub const DEFAULT_IPM_SIZE: (usize, usize) = (256, 512);

/// What a run prints to stderr while it goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Log {
    Off,
    /// Skipped frames only.
    Errors,
    /// Skipped frames and warnings (colours outside the palette, missing labels, ...).
    All,
}

impl Log {
    /// Whether skipped frames are printed.
    pub fn errors(self) -> bool {
        self != Log::Off
    }

    /// Whether warnings are printed.
    pub fn warnings(self) -> bool {
        self == Log::All
    }
}

/// Where a run writes.
#[derive(Debug, Clone)]
pub struct OutputOptions {
    pub dir: PathBuf,
    /// Write into an existing non-empty folder.
    pub force: bool,
    /// Replace the folder without `force` when it holds only an earlier run's outputs
    /// (run_bev's default `./bev_out`).
    pub replace_own: bool,
    pub panels: bool,
}

#[derive(Debug, Clone)]
pub struct RunOptions {
    /// A Cam2BEV-layout set: front/, rear/, left/, right/, optional bev+occlusion/.
    pub input: PathBuf,
    pub rig: PathBuf,
    /// None: IPM baseline only.
    pub model: Option<PathBuf>,
    /// None: write nothing (evaluate).
    pub output: Option<OutputOptions>,
    pub sync_tolerance_ms: Option<f64>,
    /// Worker threads per CPU stage; 0 = one per CPU core (at most 8).
    pub threads: usize,
    /// Network grid of an IPM-only run (a model fixes its own); None = [`DEFAULT_IPM_SIZE`].
    pub ipm_size: Option<(usize, usize)>,
    /// Progress bar with frames/s on stderr.
    pub progress: bool,
    /// What to print to stderr as it happens (everything is in the report either way).
    pub log: Log,
    /// Process at most this many frames (in set order).
    pub limit: Option<usize>,
    /// RGB camera frames: segment each with a segmenter first (`run_bev --rgb`).
    pub rgb: Option<RgbOptions>,
    /// With `rgb`: also score the segmenter's output against the set's class images in
    /// `<camera>/` (beside `<camera>-rgb/`), per native pixel (`evaluate --rgb`).
    pub score_segmenter: bool,
    /// `--shard K/N`: only the frames whose stem hashes to shard K (docs/scale_out.md).
    pub shard: Option<Shard>,
    /// `--resume`: keep the frames whose outputs in the output folder are complete, redo the
    /// rest; the folder may hold an earlier run's outputs without `force`.
    pub resume: bool,
    /// Frames the network runs at once (`--in-flight`), each stream its own session and GPU
    /// queue; 0 = [`auto_in_flight`]. Outputs do not depend on it.
    pub in_flight: usize,
    /// Colours within this distance (Euclidean, 8-bit RGB) of a palette colour take the class
    /// of the nearest one and are counted (JPEG / resampling noise); 0 = exact colours only.
    pub palette_tolerance: f64,
    /// `--strict-palette`: a colour not exactly in its palette gives its frame up (the
    /// tolerance is then unused).
    pub strict_palette: bool,
}

/// Network streams of a run of `frames` frames when `--in-flight` is not given: two from
/// [`IN_FLIGHT_MIN_FRAMES`] frames on (docs/run_bev.md "Throughput": 1.4 - 2.1x the
/// frames/s on lavapipe), else one (a short run would spend more on the second load).
pub fn auto_in_flight(frames: usize) -> usize {
    if frames >= IN_FLIGHT_MIN_FRAMES {
        2
    } else {
        1
    }
}

/// The set size from which a run keeps two frames in flight by default.
pub const IN_FLIGHT_MIN_FRAMES: usize = 16;

/// The RGB front end: which segmenter and class map (see [`super::segmenter`]), and what it
/// hands the network.
#[derive(Debug, Clone)]
pub struct RgbOptions {
    pub segmenter: PathBuf,
    pub class_map: PathBuf,
    /// The hand-off to the BEV network (`--camera-input`); None: what the model's metadata
    /// file says ([`CameraInput::of_model`]). In a [`RunReport`], the one the run used.
    pub camera_input: Option<CameraInput>,
}

impl Default for RgbOptions {
    /// The shipped segmenter and its identity class map.
    fn default() -> Self {
        RgbOptions {
            segmenter: super::segmenter::default_segmenter(),
            class_map: super::segmenter::default_class_map(),
            camera_input: None,
        }
    }
}

/// The camera folder of each rig camera in an RGB set: `<camera>-rgb/` when present (a
/// dataset written with `make_dataset --rgb`, whose `<camera>/` holds the class images),
/// else `<camera>/`.
pub fn rgb_camera_folders(input: &Path, cameras: &[&str]) -> Vec<String> {
    cameras
        .iter()
        .map(|c| {
            let rgb = format!("{c}-rgb");
            if input.join(&rgb).is_dir() {
                rgb
            } else {
                c.to_string()
            }
        })
        .collect()
}

impl RunOptions {
    /// The shipped defaults: examples/data, the shipped rig and model, no outputs.
    pub fn new(input: &Path) -> RunOptions {
        RunOptions {
            input: input.to_path_buf(),
            rig: Rig::default_dir(),
            model: Some(default_model()),
            output: None,
            sync_tolerance_ms: None,
            threads: 0,
            ipm_size: None,
            progress: false,
            log: Log::Off,
            limit: None,
            rgb: None,
            score_segmenter: false,
            shard: None,
            resume: false,
            in_flight: 0,
            palette_tolerance: crate::bev::palette::DEFAULT_TOLERANCE,
            strict_palette: false,
        }
    }
}

/// The shipped network.
pub fn default_model() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/weights/bev_unetxst.onnx"
    ))
}

/// The shipped network for photos (`--rgb`): the same architecture fine-tuned on the default
/// segmenter's output, whose errors the class-image network was never shown (docs/model.md,
/// issue 20). Class images keep [`default_model`].
pub fn default_rgb_model() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/weights/bev_unetxst_rgb.onnx"
    ))
}

/// The BEV network a command line runs: an explicit `--model` wins; without one, photos
/// (`--rgb`) get [`default_rgb_model`] and class images [`default_model`].
pub fn choose_model(explicit: Option<&Path>, rgb: bool) -> PathBuf {
    match explicit {
        Some(p) => p.to_path_buf(),
        None if rgb => default_rgb_model(),
        None => default_model(),
    }
}

/// The shipped sample set.
pub fn default_input() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/data"))
}

/// Runs the network (or only the IPM baseline) over a set. Errors that stop the whole run
/// (no such folder, bad rig, model, output folder refused) are `Err`; per-frame problems are
/// in the report, and the run goes on.
pub fn run(opts: &RunOptions) -> Result<RunReport> {
    let Validated {
        setup,
        set,
        network,
        mut load_seconds,
        failed,
        warnings,
    } = validate::validate(opts)?;
    let has_net = network.is_some();
    let out = prepare_outputs(opts, &setup, has_net)?;
    let class_names = setup.bev_palette.class_names().to_vec();
    // `--resume`: the frames already complete in the output folder, and the rest.
    let (todo, index_of, done) = match (&out, opts.resume) {
        (Some(o), true) => split_complete(&set.frames, o, &setup, has_net, class_names.len()),
        _ => (
            set.frames.clone(),
            (0..set.frames.len()).collect(),
            Vec::new(),
        ),
    };
    // Frames in flight: the extra streams load after the first (their kernels are its
    // cached choices), before the frames start; their load counts in load_seconds.
    let mut networks: Vec<BevNetwork> = network.into_iter().collect();
    if let Some(first) = networks.first() {
        let streams = match opts.in_flight {
            0 => auto_in_flight(todo.len()),
            n => n.min(todo.len()).max(1),
        };
        let t = std::time::Instant::now();
        let rig = Rig::load(&opts.rig)?;
        let more = (1..streams)
            .map(|_| first.another_stream(&rig))
            .collect::<Result<Vec<_>>>()?;
        networks.extend(more);
        load_seconds += t.elapsed().as_secs_f64();
    }
    let progress = Progress::new(opts.progress, opts.log, todo.len());
    let work = Work {
        setup: &setup,
        frames: &todo,
        out: out.as_ref(),
        progress: &progress,
        class_names,
        has_net,
        threads: opts.threads,
    };
    let mut totals = workers::run_frames(&work, &mut networks)?;
    totals.outcomes.remap(&index_of);
    let resumed = done.len();
    for (index, record) in done {
        totals.outcomes.record(index, None, &[]);
        if record.labelled {
            totals.scores.frames += 1;
            totals.scores.ipm.merge(&record.ipm)?;
            if let (Some(a), Some(b)) = (totals.scores.network.as_mut(), &record.network) {
                a.merge(b)?;
            }
        }
    }
    let ctx = ReportContext {
        failed,
        warnings,
        has_labels: set.has_labels,
        load_seconds,
        size: setup.size,
        input_size: setup.input_size,
        model: opts.model.clone(),
        // The hand-off the run used, whether chosen or read from the model's metadata.
        segmenter: opts.rgb.clone().map(|r| RgbOptions {
            camera_input: Some(setup.camera_input),
            ..r
        }),
        out: out.as_ref().map(|o| o.dir.root.clone()),
        shard: opts.shard,
        resumed,
        scale_out: scale_out(opts),
        network_streams: networks.len(),
        palette: palette_summary(opts, &setup),
        names: set.frames.iter().map(|f| f.name.clone()).collect(),
    };
    let report = report::assemble(ctx, totals);
    if let Some(o) = &out {
        report::write_files(&report, &o.dir)?;
    }
    Ok(report)
}

/// The palette mode and what it snapped (the frames processed by this run, not resumed ones).
fn palette_summary(opts: &RunOptions, setup: &Setup) -> report::PaletteSummary {
    let (camera, label) = setup.palette_counts.totals();
    report::PaletteSummary {
        tolerance: setup.input_palette.tolerance(),
        strict: opts.strict_palette,
        snapped_camera_pixels: camera,
        snapped_label_pixels: label,
    }
}

/// Whether a run writes per-frame records (`frames/<frame>.json`) and the scale-out keys of
/// summary.json.
fn scale_out(opts: &RunOptions) -> bool {
    opts.shard.is_some() || opts.resume
}

/// `--resume`: splits `frames` into those to process (with their index in `frames`) and those
/// whose outputs are complete (index, stored record). Complete: `frames/<frame>.json` reads
/// back for this run's classes and mode, and every PNG the run would write for the frame
/// (`bev/` or `ipm/`, `panels/` when panels are on) decodes fully to its size.
fn split_complete(
    frames: &[Frame],
    out: &Outputs,
    setup: &Setup,
    has_net: bool,
    classes: usize,
) -> (Vec<Frame>, Vec<usize>, Vec<(usize, FrameRecord)>) {
    let (h, w) = setup.size;
    let sub = if has_net { "bev" } else { "ipm" };
    let (mut todo, mut index_of, mut done) = (Vec::new(), Vec::new(), Vec::new());
    for (i, f) in frames.iter().enumerate() {
        let record = out.dir.path(RECORDS_DIR).join(format!("{}.json", f.name));
        let complete = FrameRecord::read(&record, &f.name, classes, has_net).filter(|_| {
            png_complete(&out.dir.path(sub).join(format!("{}.png", f.name)), w, h)
                && out.panel.as_ref().is_none_or(|p| {
                    png_complete(
                        &out.dir.path("panels").join(format!("{}.png", f.name)),
                        p.layout.width,
                        p.layout.height,
                    )
                })
        });
        match complete {
            Some(r) => done.push((i, r)),
            None => {
                todo.push(f.clone());
                index_of.push(i);
            }
        }
    }
    (todo, index_of, done)
}

/// Stage 2: the output folder (with the subfolders this run writes) and the panel renderer;
/// None without an output folder.
fn prepare_outputs(opts: &RunOptions, setup: &Setup, has_net: bool) -> Result<Option<Outputs>> {
    let Some(o) = &opts.output else {
        return Ok(None);
    };
    let subdirs: &[&str] = match (has_net, o.panels) {
        (true, true) => &["bev", "panels"],
        (true, false) => &["bev"],
        (false, true) => &["ipm", "panels"],
        (false, false) => &["ipm"],
    };
    let mut subdirs = subdirs.to_vec();
    if scale_out(opts) {
        subdirs.push(RECORDS_DIR);
    }
    let dir = OutputDir::prepare_with(
        &o.dir,
        &opts.input,
        Prepare {
            force: o.force,
            replace_own: o.replace_own,
            resume: opts.resume,
        },
        &subdirs,
    )?;
    let (h, w) = setup.size;
    let panel = o.panels.then(|| {
        let layout = if setup.segmenter.is_some() {
            PanelLayout::with_rgb_row(h, w)
        } else {
            PanelLayout::new(h, w)
        };
        Panel::new(layout, &setup.input_palette, &setup.bev_palette)
    });
    Ok(Some(Outputs {
        dir,
        panel,
        records: scale_out(opts),
    }))
}

/// Whether a set folder has labels (for callers that need them).
pub fn has_label_dir(dir: &Path) -> bool {
    dir.join(LABEL_DIR).is_dir()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::scores::json_str;
    use crate::Error;

    /// The run_bev fixture set (2 frames) copied to a fresh temporary folder.
    fn fixture_copy(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("bevrt-run-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/run_bev/set");
        for sub in ["front", "rear", "left", "right", LABEL_DIR] {
            std::fs::create_dir_all(dir.join("set").join(sub)).unwrap();
            for stem in ["0000", "0001"] {
                let file = format!("{stem}.png");
                std::fs::copy(
                    from.join(sub).join(&file),
                    dir.join("set").join(sub).join(&file),
                )
                .unwrap();
            }
        }
        dir
    }

    /// A camera PNG missing in one frame and truncated in the other: each frame is given up
    /// with its typed error (frame, stage, cause) and the report's lines are as before.
    #[test]
    fn missing_and_corrupt_camera_pngs_are_typed_frame_errors() {
        let dir = fixture_copy("typed");
        let set = dir.join("set");
        std::fs::remove_file(set.join("left/0000.png")).unwrap();
        let bad = set.join("front/0001.png");
        let bytes = std::fs::read(&bad).unwrap();
        std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
        let mut opts = RunOptions::new(&set);
        opts.model = None;
        opts.ipm_size = Some((64, 128));
        opts.threads = 2;
        opts.output = Some(OutputOptions {
            dir: dir.join("out"),
            force: false,
            replace_own: false,
            panels: false,
        });
        let report = run(&opts).unwrap();
        assert_eq!(report.frames, 0);
        assert_eq!(report.failed.len(), 2, "{:?}", report.failed);

        let missing = &report.failed[0];
        let line = "frame `0000`: missing in left/0000.png (skipped)";
        assert_eq!(
            (missing.frame.as_str(), missing.stage),
            ("0000", Stage::Discover)
        );
        assert!(matches!(&missing.kind, FrameErrorKind::Incomplete(t) if t == line));
        assert_eq!(missing.message(), line);
        assert_eq!(missing.log_line(), format!("error: {line}"));

        let corrupt = &report.failed[1];
        assert_eq!(
            (corrupt.frame.as_str(), corrupt.stage),
            ("0001", Stage::Decode)
        );
        let FrameErrorKind::Failed(e) = &corrupt.kind else {
            panic!("{corrupt:?}");
        };
        assert!(
            matches!(&**e, Error::Data { file, .. } if *file == bad),
            "{e:?}"
        );
        let message = corrupt.message();
        assert_eq!(message, e.to_string());
        assert!(message.starts_with(&format!("{}: cannot decode image: ", bad.display())));
        assert_eq!(
            corrupt.log_line(),
            format!("error: frame `0001` skipped: {message}")
        );

        let summary = std::fs::read_to_string(dir.join("out/summary.json")).unwrap();
        let failed = format!(
            " \"failed\": [{{\"frame\": \"0000\", \"error\": {}}},\n  {{\"frame\": \"0001\", \"error\": {}}}],\n",
            json_str(line),
            json_str(&message)
        );
        assert!(summary.contains(&failed), "{summary}");
        assert!(report.summary_line().starts_with("0 frames in "));
        assert!(report.summary_line().contains(" frames/s, 2 failed"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
