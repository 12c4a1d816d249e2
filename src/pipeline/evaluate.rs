//! Evaluation of the network against the IPM baseline over one labelled split (issue 6):
//! the run engine with no outputs, every frame required to be complete and labelled, one
//! confusion matrix per model summed over the split on the network's output grid.
//!
//! Bad data is refused with every problem named by file: a missing folder, file names that do
//! not match across the folders, a label of the wrong size, a label with colours outside the
//! BEV palette, an unreadable image. Camera pixels outside the input palette are warned about
//! per file (they encode to all-zero one-hot, as in training) but do not stop the evaluation.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::report::FrameError;
use super::run::{run, Log, RunOptions, RunReport};
use super::scores::{json_f64, Scores};
use crate::bev::frames::{discover, LABEL_DIR};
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
        }
    }
}

#[derive(Debug, Clone)]
pub struct EvalReport {
    pub run: RunReport,
    pub scores: Scores,
}

impl EvalReport {
    pub fn frames(&self) -> usize {
        self.scores.frames
    }

    /// Mean network time per frame (upload, execute, download), ms.
    pub fn ms_per_frame(&self) -> f64 {
        self.run.network_ms_per_frame
    }

    /// `{"frames": N, "network": {"miou": .., "iou": {..}}, "ipm": {..}, "ms_per_frame": ..}`,
    /// IoU in percent.
    pub fn json(&self) -> String {
        let net = self
            .scores
            .network
            .as_ref()
            .map(|n| self.scores.matrix_json(n))
            .unwrap_or("null".into());
        format!(
            "{{\"frames\": {}, \"network\": {}, \"ipm\": {}, \"ms_per_frame\": {}}}",
            self.scores.frames,
            net,
            self.scores.matrix_json(&self.scores.ipm),
            json_f64(self.ms_per_frame())
        )
    }

    pub fn table(&self) -> String {
        self.scores.table()
    }
}

fn png_stems(dir: &Path) -> Result<BTreeSet<String>> {
    let mut out = BTreeSet::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")) {
            if let Some(s) = p.file_stem().and_then(|s| s.to_str()) {
                if !s.starts_with('.') {
                    out.insert(s.to_string());
                }
            }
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
    let set = discover(data, &rig.camera_names(), None)?;
    let mut problems = set.problems.clone();
    let frames: BTreeSet<&str> = set.frames.iter().map(|f| f.name.as_str()).collect();
    let mut camera_stems = BTreeSet::new();
    for cam in rig.camera_names() {
        camera_stems.extend(png_stems(&data.join(cam))?);
    }
    for stem in png_stems(&label_dir)? {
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
    })
}
