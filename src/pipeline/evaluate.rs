//! Evaluation of the network against the IPM baseline over one labelled split (issue 6):
//! the run engine with no outputs, every frame required to be complete and labelled, one
//! confusion matrix per model summed over the split on the network's output grid.
//!
//! Bad data is refused with every problem named by file: a missing folder, file names that do
//! not match across the folders, a label of the wrong size, a label with colours outside the
//! BEV palette, an unreadable image. Camera pixels outside the input palette are warned about
//! per file (they encode to all-zero one-hot, as in training) but do not stop the evaluation.
//!
//! `rgb` (`evaluate --rgb`, issue 20): the cameras are the split's photos in `<camera>-rgb/`,
//! segmented first exactly as `run_bev --rgb` does; the segmenter is scored too, per native
//! pixel against the class images in `<camera>/` (its pixel mIoU over the input classes).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::network::CameraInput;
use super::report::FrameError;
use super::run::{rgb_camera_folders, run, Log, RgbOptions, RunOptions, RunReport};
use super::scores::{json_f64, json_str, Scores};
use crate::bev::frames::{discover, LABEL_DIR};
use crate::bev::metrics::ConfusionMatrix;
use crate::bev::palette::Palette;
use crate::bev::rig::Rig;
use crate::{Error, Result};

#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// One split folder: front/, rear/, left/, right/, bev+occlusion/.
    pub data: PathBuf,
    pub model: PathBuf,
    pub rig: PathBuf,
    pub threads: usize,
    pub progress: bool,
    /// Print warnings to stderr as they happen.
    pub log: bool,
    /// Photos through this segmenter (`--rgb`) instead of the class images.
    pub rgb: Option<RgbOptions>,
}

impl EvalOptions {
    pub fn new(data: &Path, model: &Path) -> EvalOptions {
        EvalOptions {
            data: data.to_path_buf(),
            model: model.to_path_buf(),
            rig: Rig::default_dir(),
            threads: 0,
            progress: false,
            log: false,
            rgb: None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct EvalReport {
    pub run: RunReport,
    pub scores: Scores,
    /// `--rgb`: the input class names (the segmenter matrix's order).
    pub input_classes: Vec<String>,
}

impl EvalReport {
    pub fn frames(&self) -> usize {
        self.scores.frames
    }

    /// Mean network time per frame (upload, execute, download), ms.
    pub fn ms_per_frame(&self) -> f64 {
        self.run.network_ms_per_frame
    }

    /// `--rgb`: the segmenter's `{"miou": .., "iou": {..}, "pixel_accuracy": ..}` (percent,
    /// input classes), else None.
    pub fn segmenter_json(&self) -> Option<String> {
        let cm = self.scores.segmenter.as_ref()?;
        let per: Vec<String> = self
            .input_classes
            .iter()
            .zip(cm.iou())
            .map(|(n, v)| format!("{}: {}", json_str(n), json_f64(v)))
            .collect();
        Some(format!(
            "{{\"miou\": {}, \"iou\": {{{}}}, \"pixel_accuracy\": {}}}",
            json_f64(cm.miou()),
            per.join(", "),
            json_f64(cm.pixel_accuracy())
        ))
    }

    /// `--rgb`: what the segmenter handed the network (one-hot of its argmax or its class
    /// probabilities).
    pub fn camera_input(&self) -> Option<CameraInput> {
        self.run.segmenter.as_ref().and_then(|r| r.camera_input)
    }

    /// The segmenter's matrix (`--rgb`).
    pub fn segmenter(&self) -> Option<&ConfusionMatrix> {
        self.scores.segmenter.as_ref()
    }

    /// `{"frames": N, "network": {"miou": .., "iou": {..}}, "ipm": {..}, "ms_per_frame": ..}`,
    /// IoU in percent; `--rgb` adds `"segmenter": {"miou": .., "iou": {..}, "pixel_accuracy": ..}`
    /// and `"camera_input": "one_hot" | "probabilities"` (the hand-off used).
    pub fn json(&self) -> String {
        let net = self
            .scores
            .network
            .as_ref()
            .map(|n| self.scores.matrix_json(n))
            .unwrap_or("null".into());
        let seg = self
            .segmenter_json()
            .map(|s| format!(", \"segmenter\": {s}"))
            .unwrap_or_default();
        let hand_off = self
            .camera_input()
            .map(|c| format!(", \"camera_input\": {}", json_str(c.name())))
            .unwrap_or_default();
        format!(
            "{{\"frames\": {}, \"network\": {}, \"ipm\": {}, \"ms_per_frame\": {}{seg}{hand_off}}}",
            self.scores.frames,
            net,
            self.scores.matrix_json(&self.scores.ipm),
            json_f64(self.ms_per_frame())
        )
    }

    /// The per-class table; `--rgb` adds the segmenter's pixel IoU per input class.
    pub fn table(&self) -> String {
        let mut t = self.scores.table();
        if let Some(cm) = self.segmenter() {
            let per: Vec<String> = self
                .input_classes
                .iter()
                .zip(cm.iou())
                .map(|(n, v)| format!("{n} {v:.2}"))
                .collect();
            t.push_str(&format!(
                "\nsegmenter (pixel IoU %, vs the class images): mIoU {:.2}, accuracy {:.2}; {}",
                cm.miou(),
                cm.pixel_accuracy(),
                per.join(", ")
            ));
        }
        t
    }
}

/// The frame stems of a folder, as frame discovery takes them (PNG or JPEG, not hidden).
fn image_stems(dir: &Path) -> Result<BTreeSet<String>> {
    let mut out = BTreeSet::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if let Some(s) = crate::bev::frames::image_stem(&p) {
            out.insert(s.to_string());
        }
    }
    Ok(out)
}

fn bad_split(data: &Path, problems: &[String]) -> Error {
    Error::data(
        data,
        format!(
            "{} problem(s) in the split:\n  {}",
            problems.len(),
            problems.join("\n  ")
        ),
    )
}

pub fn evaluate(opts: &EvalOptions) -> Result<EvalReport> {
    let data = &opts.data;
    if !data.is_dir() {
        return Err(Error::data(data, "evaluation split folder does not exist"));
    }
    let label_dir = data.join(LABEL_DIR);
    if !label_dir.is_dir() {
        return Err(Error::data(
            &label_dir,
            format!("label folder `{LABEL_DIR}/` missing; evaluation needs labels"),
        ));
    }
    // Structural problems first (cheap, before the model is compiled): frames missing in a
    // folder, missing labels, labels of no frame.
    let rig = Rig::load(&opts.rig)?;
    let folders: Vec<String> = match &opts.rgb {
        Some(_) => rgb_camera_folders(data, &rig.camera_names()),
        None => rig.camera_names().iter().map(|c| c.to_string()).collect(),
    };
    let folder_refs: Vec<&str> = folders.iter().map(String::as_str).collect();
    let set = discover(data, &folder_refs, None)?;
    let mut problems = set.problems.clone();
    let frames: BTreeSet<&str> = set.frames.iter().map(|f| f.name.as_str()).collect();
    let mut camera_stems = BTreeSet::new();
    for cam in &folders {
        camera_stems.extend(image_stems(&data.join(cam))?);
    }
    for stem in image_stems(&label_dir)? {
        if !frames.contains(stem.as_str()) && !camera_stems.contains(&stem) {
            problems.push(format!(
                "{}: no camera images of that name",
                label_dir.join(format!("{stem}.png")).display()
            ));
        }
    }
    if !problems.is_empty() {
        return Err(bad_split(data, &problems));
    }

    let mut ro = RunOptions::new(data);
    ro.rig = opts.rig.clone();
    ro.model = Some(opts.model.clone());
    ro.threads = opts.threads;
    ro.progress = opts.progress;
    ro.log = Log::Off;
    ro.rgb = opts.rgb.clone();
    ro.score_segmenter = opts.rgb.is_some();
    let report = run(&ro)?;
    // Per-frame problems: unreadable images, labels of the wrong size or with colours
    // outside the BEV palette.
    let mut problems: Vec<String> = report.failed.iter().map(FrameError::message).collect();
    for w in &report.warnings {
        if w.contains("outside the BEV palette") || w.contains("no label") {
            problems.push(w.clone());
        } else if opts.log {
            eprintln!("warning: {w}");
        }
    }
    if !problems.is_empty() {
        return Err(bad_split(data, &problems));
    }
    let scores = report
        .scores
        .clone()
        .ok_or_else(|| Error::data(data, "no labelled frame could be scored"))?;
    Ok(EvalReport {
        run: report,
        scores,
        input_classes: Palette::input_default()?.class_names().to_vec(),
    })
}
