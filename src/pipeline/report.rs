//! Stage 4 of a run, the report: what each frame came to ([`FrameError`] for a frame that was
//! skipped), the [`RunReport`] with its one-line and JSON summaries, and the report files
//! (`metrics.json`, `summary.json`) of an output folder.

use std::path::PathBuf;
use std::sync::Arc;

use super::outdir::{self, OutputDir};
use super::run::RgbOptions;
use super::scores::{json_f64, json_str, Scores};
use super::shard::Shard;
use crate::{Error, Result};

/// The stage of a run at which a frame was given up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Frame discovery: the frame is not in every camera folder (or not within the sync
    /// tolerance).
    Discover,
    /// Reading its PNGs, segmenting (`--rgb`), resizing, the IPM baseline, its label.
    Decode,
    /// The network run.
    Network,
    /// Scores and the output PNGs.
    Encode,
}

/// Why a frame was given up.
#[derive(Debug, Clone)]
pub enum FrameErrorKind {
    /// Discovery skipped it; discovery's own line (which names the frame and the missing
    /// files).
    Incomplete(String),
    /// A file of the frame could not be used, or a step on it failed (shared so that the
    /// report stays `Clone`).
    Failed(Arc<Error>),
}

/// A frame that was not processed: which, at which stage, and why (naming the file).
#[derive(Debug, Clone)]
pub struct FrameError {
    pub frame: String,
    pub stage: Stage,
    pub kind: FrameErrorKind,
}

impl FrameError {
    /// A frame given up at `stage` because of `error`.
    pub fn new(frame: &str, stage: Stage, error: Error) -> FrameError {
        FrameError {
            frame: frame.to_string(),
            stage,
            kind: FrameErrorKind::Failed(Arc::new(error)),
        }
    }

    /// The text of the report, `summary.json`'s `"error"` and evaluate's problem list.
    pub fn message(&self) -> String {
        match (&self.kind, self.stage) {
            (FrameErrorKind::Incomplete(text), _) => text.clone(),
            (FrameErrorKind::Failed(e), Stage::Network) => format!("network: {e}"),
            (FrameErrorKind::Failed(e), _) => e.to_string(),
        }
    }

    /// The stderr line (`--log`): discovery's line as it is, any other failure with the frame.
    pub fn log_line(&self) -> String {
        match self.kind {
            FrameErrorKind::Incomplete(_) => format!("error: {}", self.message()),
            FrameErrorKind::Failed(_) => {
                format!("error: frame `{}` skipped: {}", self.frame, self.message())
            }
        }
    }
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message())
    }
}

#[derive(Debug, Clone)]
pub struct RunReport {
    /// Frames processed (outputs written when there is an output folder).
    pub frames: usize,
    /// Names of the processed frames, in set order.
    pub frame_names: Vec<String>,
    /// Frames skipped: missing in a camera, unreadable or unusable files.
    pub failed: Vec<FrameError>,
    /// Non-fatal problems (colours outside the palette, missing labels, unused images).
    pub warnings: Vec<String>,
    /// Wall time of the frame loop (after setup and model load), seconds.
    pub seconds: f64,
    pub frames_per_s: f64,
    /// Model load + compile time, seconds (0 without a model).
    pub load_seconds: f64,
    /// Mean time of one network run (upload, execute, download), ms; 0 without a model.
    pub network_ms_per_frame: f64,
    /// Scores when the set has labels (over the labelled processed frames).
    pub scores: Option<Scores>,
    pub out: Option<PathBuf>,
    /// Network grid (h, w).
    pub size: (usize, usize),
    /// The network's camera input size (h, w): `size` times a whole factor.
    pub input_size: (usize, usize),
    pub model: Option<PathBuf>,
    /// `--rgb`: the segmenter and class map used.
    pub segmenter: Option<RgbOptions>,
    /// Files written (class maps and panels), in no particular order.
    pub written: usize,
    /// `--shard K/N`: the shard this run processed.
    pub shard: Option<Shard>,
    /// `--resume`: frames found complete in the output folder and not redone (they are in
    /// `frames` / `frame_names` and their stored scores in `scores`).
    pub resumed: usize,
    /// Whether the run wrote per-frame records (`--shard` / `--resume`); summary.json then
    /// also holds `"shard"` and `"resumed"`.
    pub scale_out: bool,
    /// Network streams the run used (frames in flight, `RunOptions::in_flight`); 0 without a
    /// model (and in a merge).
    pub network_streams: usize,
    /// How colours were matched to the palettes and how many pixels were snapped.
    pub palette: PaletteSummary,
}

/// Palette matching of a run (summary.json `"palette"`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PaletteSummary {
    /// Colours within this RGB distance of a palette colour took its class (0: exact only).
    pub tolerance: f64,
    /// `--strict-palette`: colours off the palette gave their frame up.
    pub strict: bool,
    /// Camera / label pixels not exactly on the palette that took the nearest colour's class.
    pub snapped_camera_pixels: u64,
    pub snapped_label_pixels: u64,
}

impl PaletteSummary {
    fn json(&self) -> String {
        format!(
            "{{\"tolerance\": {}, \"strict\": {}, \"snapped_camera_pixels\": {}, \"snapped_label_pixels\": {}}}",
            json_f64(self.tolerance),
            self.strict,
            self.snapped_camera_pixels,
            self.snapped_label_pixels
        )
    }

    /// The run's one warning about snapped pixels, None when there were none.
    fn warning(&self) -> Option<String> {
        let (c, l) = (self.snapped_camera_pixels, self.snapped_label_pixels);
        (c + l > 0).then(|| {
            format!(
                "{c} camera and {l} label pixels were not exactly palette colours and took the \
                 class of the nearest one within RGB distance {} (--strict-palette refuses them)",
                self.tolerance
            )
        })
    }
}

impl RunReport {
    pub fn ok(&self) -> bool {
        self.failed.is_empty()
    }

    /// The one-line human summary.
    pub fn summary_line(&self) -> String {
        let mut s = format!(
            "{} frames in {:.2} s, {:.2} frames/s",
            self.frames, self.seconds, self.frames_per_s
        );
        if !self.failed.is_empty() {
            s.push_str(&format!(", {} failed", self.failed.len()));
        }
        if self.resumed > 0 {
            s.push_str(&format!(", {} already complete (resumed)", self.resumed));
        }
        let snapped = self.palette.snapped_camera_pixels + self.palette.snapped_label_pixels;
        if snapped > 0 {
            s.push_str(&format!(", {snapped} pixels snapped to the palettes"));
        }
        if let Some(sc) = &self.scores {
            match &sc.network {
                Some(n) => s.push_str(&format!(
                    ", mIoU {:.2} % (IPM baseline {:.2} %) over {} labelled frames",
                    n.miou(),
                    sc.ipm.miou(),
                    sc.frames
                )),
                None => s.push_str(&format!(
                    ", IPM baseline mIoU {:.2} % over {} labelled frames",
                    sc.ipm.miou(),
                    sc.frames
                )),
            }
        }
        if let Some(o) = &self.out {
            s.push_str(&format!(", outputs in {}", o.display()));
        }
        s
    }

    /// The report on stdout as `tool` prints it: summary.json's object with `json`, else
    /// `tool: <summary line>` (run_bev and merge_bev share this).
    pub fn print_summary(&self, tool: &str, json: bool) {
        if json {
            println!("{}", self.summary_json());
        } else {
            println!("{tool}: {}", self.summary_line());
        }
    }

    /// The machine-readable summary: one JSON object on one line.
    pub fn summary_json(&self) -> String {
        let mut f = vec![
            format!("\"frames\": {}", self.frames),
            format!("\"failed\": {}", self.failed.len()),
            format!("\"seconds\": {}", json_f64(self.seconds)),
            format!("\"frames_per_s\": {}", json_f64(self.frames_per_s)),
            format!(
                "\"network_ms_per_frame\": {}",
                json_f64(self.network_ms_per_frame)
            ),
            format!("\"size\": [{}, {}]", self.size.0, self.size.1),
            format!(
                "\"input_size\": [{}, {}]",
                self.input_size.0, self.input_size.1
            ),
            format!(
                "\"mode\": {}",
                json_str(if self.model.is_some() {
                    "network"
                } else {
                    "ipm"
                })
            ),
        ];
        if let Some(sc) = &self.scores {
            let miou = sc.network.as_ref().map(|n| n.miou()).unwrap_or(f64::NAN);
            f.push(format!("\"labelled_frames\": {}", sc.frames));
            f.push(format!("\"miou\": {}", json_f64(miou)));
            f.push(format!("\"ipm_miou\": {}", json_f64(sc.ipm.miou())));
        }
        f.push(format!(
            "\"out\": {}",
            self.out
                .as_ref()
                .map(|o| json_str(&o.display().to_string()))
                .unwrap_or("null".into())
        ));
        format!("{{{}}}", f.join(", "))
    }

    /// metrics.json: `{"frames": N, "network": {"miou", "iou"}, "ipm": {..}, "classes": [..],
    /// "network_confusion": {"counts": [[..]], "ignored": k}, "ipm_confusion": {..}}`
    /// (see [`Scores::metrics_json`]).
    pub fn metrics_json(&self) -> Option<String> {
        Some(self.scores.as_ref()?.metrics_json())
    }

    /// summary.json (what [`write_files`] writes).
    pub fn summary_file_json(&self) -> String {
        let failed: Vec<String> = self
            .failed
            .iter()
            .map(|x| {
                format!(
                    "{{\"frame\": {}, \"error\": {}}}",
                    json_str(&x.frame),
                    json_str(&x.message())
                )
            })
            .collect();
        let warnings: Vec<String> = self.warnings.iter().map(|w| json_str(w)).collect();
        let names: Vec<String> = self.frame_names.iter().map(|w| json_str(w)).collect();
        let scale_out = if self.scale_out {
            format!(
                ",\n \"shard\": {},\n \"resumed\": {}",
                self.shard
                    .map(|s| format!("{{\"index\": {}, \"count\": {}}}", s.index, s.count))
                    .unwrap_or_else(|| "null".into()),
                self.resumed
            )
        } else {
            String::new()
        };
        format!(
            "{{\"summary\": {},\n \"model\": {},\n \"segmenter\": {},\n \"load_seconds\": {},\n \"frame_names\": [{}],\n \"failed\": [{}],\n \"warnings\": [{}],\n \"palette\": {}{}}}\n",
            self.summary_json(),
            self.model.as_ref().map(|m| json_str(&m.display().to_string())).unwrap_or("null".into()),
            self.segmenter.as_ref().map(|r| format!(
                "{{\"model\": {}, \"class_map\": {}{}}}",
                json_str(&r.segmenter.display().to_string()),
                json_str(&r.class_map.display().to_string()),
                r.camera_input.map(|c| format!(", \"camera_input\": {}", json_str(c.name()))).unwrap_or_default()
            )).unwrap_or("null".into()),
            json_f64(self.load_seconds),
            names.join(", "),
            failed.join(",\n  "),
            warnings.join(",\n  "),
            self.palette.json(),
            scale_out
        )
    }
}

/// What the frames of a run came to, gathered by the encode workers in the order they finish.
/// 16 bytes per frame (its index, and a boxed error only for a frame given up): the names
/// come from the frame list when the report is assembled, so a long run's bookkeeping stays
/// small (docs/reliability.md "Soak").
#[derive(Default)]
pub(super) struct Outcomes {
    /// (index in the set, why the frame was given up).
    frames: Vec<(usize, Option<Box<FrameError>>)>,
    /// Warnings of the processed frames (colours outside the palettes, ...).
    warnings: Vec<String>,
}

impl Outcomes {
    pub(super) fn record(&mut self, index: usize, error: Option<FrameError>, warnings: &[String]) {
        self.frames.push((index, error.map(Box::new)));
        self.warnings.extend(warnings.iter().cloned());
    }

    /// Renumbers the frames: index `i` becomes `map[i]` (a run over part of the set).
    pub(super) fn remap(&mut self, map: &[usize]) {
        for f in &mut self.frames {
            f.0 = map[f.0];
        }
    }

    /// Set order for the frames; the warnings sorted (they arrive in no fixed order).
    fn sorted(mut self) -> Self {
        self.frames.sort_by_key(|f| f.0);
        self.warnings.sort();
        self
    }
}

/// What the worker stage measured and gathered.
pub(super) struct FrameTotals {
    pub outcomes: Outcomes,
    pub scores: Scores,
    pub written: usize,
    /// Wall time of the frame loop, seconds.
    pub seconds: f64,
    pub net_ms_total: f64,
    pub net_runs: usize,
}

/// What the report takes from the run's setup.
pub(super) struct ReportContext {
    /// Frames skipped by discovery and discovery's warnings.
    pub failed: Vec<FrameError>,
    pub warnings: Vec<String>,
    pub has_labels: bool,
    pub load_seconds: f64,
    pub size: (usize, usize),
    pub input_size: (usize, usize),
    pub model: Option<PathBuf>,
    pub segmenter: Option<RgbOptions>,
    pub out: Option<PathBuf>,
    pub shard: Option<Shard>,
    pub resumed: usize,
    pub scale_out: bool,
    pub network_streams: usize,
    pub palette: PaletteSummary,
    /// The name of every frame of the set, by index.
    pub names: Vec<String>,
}

/// The report: discovery's skipped frames and warnings first, then the run's, in set order.
pub(super) fn assemble(ctx: ReportContext, totals: FrameTotals) -> RunReport {
    let ReportContext {
        mut failed,
        mut warnings,
        ..
    } = ctx;
    let outcomes = totals.outcomes.sorted();
    let mut frame_names = Vec::new();
    for (index, outcome) in outcomes.frames {
        match outcome {
            None => frame_names.push(ctx.names[index].clone()),
            Some(e) => failed.push(*e),
        }
    }
    warnings.extend(outcomes.warnings);
    warnings.extend(ctx.palette.warning());
    let processed = frame_names.len() - ctx.resumed;
    let seconds = totals.seconds;
    RunReport {
        frames: frame_names.len(),
        frame_names,
        failed,
        warnings,
        seconds,
        frames_per_s: if seconds > 0.0 {
            processed as f64 / seconds
        } else {
            0.0
        },
        load_seconds: ctx.load_seconds,
        network_ms_per_frame: if totals.net_runs > 0 {
            totals.net_ms_total / totals.net_runs as f64
        } else {
            0.0
        },
        scores: (ctx.has_labels && totals.scores.frames > 0).then_some(totals.scores),
        out: ctx.out,
        size: ctx.size,
        input_size: ctx.input_size,
        model: ctx.model,
        segmenter: ctx.segmenter,
        written: totals.written,
        shard: ctx.shard,
        resumed: ctx.resumed,
        scale_out: ctx.scale_out,
        network_streams: ctx.network_streams,
        palette: ctx.palette,
    }
}

/// `metrics.json` (when scored) and `summary.json` of an output folder, atomically.
pub(super) fn write_files(report: &RunReport, dir: &OutputDir) -> Result<()> {
    if let Some(m) = report.metrics_json() {
        outdir::write_atomic(&dir.path("metrics.json"), format!("{m}\n").as_bytes())?;
    }
    outdir::write_atomic(
        &dir.path("summary.json"),
        report.summary_file_json().as_bytes(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_network_failure_says_network_and_names_its_frame() {
        let e = FrameError::new("0003", Stage::Network, Error::invalid("session", "boom"));
        assert_eq!(e.frame, "0003");
        assert!(matches!(&e.kind, FrameErrorKind::Failed(x) if x.to_string() == "session: boom"));
        assert_eq!(e.message(), "network: session: boom");
        assert_eq!(e.to_string(), e.message());
        assert_eq!(
            e.log_line(),
            "error: frame `0003` skipped: network: session: boom"
        );
        // Decode and encode failures are the error's own text.
        let e = FrameError::new(
            "0004",
            Stage::Encode,
            Error::data("out/bev/0004.png", "full"),
        );
        assert_eq!(e.message(), "out/bev/0004.png: full");
        assert_eq!(
            e.log_line(),
            "error: frame `0004` skipped: out/bev/0004.png: full"
        );
    }
}
