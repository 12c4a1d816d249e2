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

use super::run::{run, Log, RunOptions, RunReport};
use super::scores::{json_f64, Scores};
use crate::bev::frames::LABEL_DIR;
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
        let net = self.scores.network.as_ref().map(|n| self.scores.matrix_json(n)).unwrap_or("null".into());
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

pub fn evaluate(opts: &EvalOptions) -> Result<EvalReport> {
    let data = &opts.data;
    if !data.is_dir() {
        return Err(Error::data(data, "evaluation split folder does not exist"));
    }
    let label_dir = data.join(LABEL_DIR);
    if !label_dir.is_dir() {
        return Err(Error::data(&label_dir, format!("label folder `{LABEL_DIR}/` missing; evaluation needs labels")));
    }
    let mut ro = RunOptions::new(data);
    ro.rig = opts.rig.clone();
    ro.model = Some(opts.model.clone());
    ro.threads = opts.threads;
    ro.progress = opts.progress;
    ro.log = Log::Off;
    let report = run(&ro)?;

    let mut problems: Vec<String> = report.failed.iter().map(|f| f.message.clone()).collect();
    for w in &report.warnings {
        let is_label_problem = w.contains("outside the BEV palette") || w.contains("no label");
        if is_label_problem {
            problems.push(w.clone());
        } else if opts.log {
            eprintln!("warning: {w}");
        }
    }
    // Labels that no frame uses (discovery names frames missing in a camera or label only).
    let frames: BTreeSet<&str> = report.frame_names.iter().map(String::as_str).collect();
    let failed: BTreeSet<&str> = report.failed.iter().map(|f| f.frame.as_str()).collect();
    for stem in png_stems(&label_dir)? {
        if !frames.contains(stem.as_str()) && !failed.contains(stem.as_str()) {
            problems.push(format!("{}: no camera images of that name", label_dir.join(format!("{stem}.png")).display()));
        }
    }
    if !problems.is_empty() {
        return Err(Error::data(
            data,
            format!("{} problem(s) in the split:\n  {}", problems.len(), problems.join("\n  ")),
        ));
    }
    let scores = report
        .scores
        .clone()
        .ok_or_else(|| Error::data(data, "no labelled frame could be scored"))?;
    Ok(EvalReport { run: report, scores })
}
