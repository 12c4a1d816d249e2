//! `merge_bev`: the output folders of several runs (the shards of one set, `run_bev --shard`)
//! -> one `metrics.json` and `summary.json` in run_bev's formats, with the confusion matrices
//! summed (integer counts), so the merged mIoU is the single run's to the last digit
//! (docs/scale_out.md).
//!
//! A frame in two inputs is an error (its counts would be added twice); a frame of the set in
//! none (with `set`), or a shard of `N` that is among no input, is named and the merge is
//! still written, the missing frames in `failed`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;

use super::network::CameraInput;
use super::outdir::{self, OutputDir};
use super::records::parse_matrix;
use super::report::{FrameError, FrameErrorKind, PaletteSummary, RunReport, Stage};
use super::run::RgbOptions;
use super::scores::Scores;
use super::shard::Shard;
use crate::bev::frames::{discover, sort_stems};
use crate::bev::rig::Rig;
use crate::{Error, Result};

#[derive(Debug, Clone)]
pub struct MergeOptions {
    /// Output folders of run_bev runs (each with summary.json, metrics.json when labelled).
    pub inputs: Vec<PathBuf>,
    /// Where the merged metrics.json and summary.json go.
    pub out: PathBuf,
    /// Write into an existing non-empty `out`.
    pub force: bool,
    /// The set the runs processed: every frame of it must be in some input.
    pub set: Option<PathBuf>,
    /// The rig whose cameras `set` is discovered with.
    pub rig: PathBuf,
}

#[derive(Debug, Clone)]
pub struct MergeReport {
    /// The merged report (what summary.json holds).
    pub report: RunReport,
    /// Frames of `set` in no input.
    pub missing: Vec<String>,
    /// `K/N` of shards among no input (all inputs sharded with the same N).
    pub missing_shards: Vec<Shard>,
}

impl MergeReport {
    /// Every frame of the set and every shard present.
    pub fn complete(&self) -> bool {
        self.missing.is_empty() && self.missing_shards.is_empty()
    }
}

/// One input folder as read back.
struct Input {
    dir: PathBuf,
    summary: Value,
    file: Value,
    metrics: Option<Value>,
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::data(path, format!("not JSON: {e}")))
}

fn strings(v: Option<&Value>) -> Vec<String> {
    v.and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

fn pair(v: Option<&Value>) -> Option<(usize, usize)> {
    let a = v?.as_array()?;
    Some((a.first()?.as_u64()? as usize, a.get(1)?.as_u64()? as usize))
}

fn f64_of(v: &Value, key: &str) -> f64 {
    v.get(key).and_then(Value::as_f64).unwrap_or(0.0)
}

impl Input {
    fn read(dir: &Path) -> Result<Input> {
        let file = read_json(&dir.join("summary.json"))?;
        let summary = file
            .get("summary")
            .cloned()
            .ok_or_else(|| Error::data(dir.join("summary.json"), "no `summary` object"))?;
        let m = dir.join("metrics.json");
        let metrics = if m.is_file() {
            Some(read_json(&m)?)
        } else {
            None
        };
        Ok(Input {
            dir: dir.to_path_buf(),
            summary,
            file,
            metrics,
        })
    }

    fn key(&self, k: &str) -> String {
        format!(
            "{} {} {}",
            self.summary.get("mode").unwrap_or(&Value::Null),
            self.summary.get(k).unwrap_or(&Value::Null),
            self.file.get("model").unwrap_or(&Value::Null)
        )
    }
}

/// Merges the inputs and writes `out/metrics.json` (when any input was scored) and
/// `out/summary.json`. Errors: an unreadable input, inputs of different modes, grids, models
/// or classes, a frame in two inputs (all such frames named with their folders).
pub fn merge(opts: &MergeOptions) -> Result<MergeReport> {
    if opts.inputs.is_empty() {
        return Err(Error::invalid("merge_bev", "no input folders given"));
    }
    let inputs: Vec<Input> = opts
        .inputs
        .iter()
        .map(|d| Input::read(d))
        .collect::<Result<_>>()?;
    let first = &inputs[0];
    for x in &inputs[1..] {
        if x.key("size") != first.key("size") || x.key("input_size") != first.key("input_size") {
            return Err(Error::data(
                x.dir.join("summary.json"),
                format!(
                    "mode, grid or model differ from {}: not runs of one job",
                    first.dir.join("summary.json").display()
                ),
            ));
        }
    }
    // Which input holds each frame (processed or skipped).
    let mut seen: BTreeMap<String, Vec<&Path>> = BTreeMap::new();
    let mut names = Vec::new();
    let mut failed = Vec::new();
    let mut warnings = Vec::new();
    // Pixels snapped to the palettes (camera, label), summed over the inputs.
    let mut snapped = (0u64, 0u64);
    for x in &inputs {
        for n in strings(x.file.get("frame_names")) {
            seen.entry(n.clone()).or_default().push(&x.dir);
            names.push(n);
        }
        for f in x
            .file
            .get("failed")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let frame = f
                .get("frame")
                .and_then(Value::as_str)
                .unwrap_or("")
                .to_string();
            let text = f
                .get("error")
                .and_then(Value::as_str)
                .unwrap_or("")
                .to_string();
            seen.entry(frame.clone()).or_default().push(&x.dir);
            failed.push(FrameError {
                frame,
                stage: Stage::Discover,
                kind: FrameErrorKind::Incomplete(text),
            });
        }
        warnings.extend(strings(x.file.get("warnings")));
        let palette = x.file.get("palette");
        let count = |key: &str| palette.and_then(|p| p.get(key)).and_then(Value::as_u64);
        snapped.0 += count("snapped_camera_pixels").unwrap_or(0);
        snapped.1 += count("snapped_label_pixels").unwrap_or(0);
    }
    let first_palette = first.file.get("palette");
    let palette = PaletteSummary {
        tolerance: first_palette
            .and_then(|p| p.get("tolerance"))
            .and_then(Value::as_f64)
            .unwrap_or(0.0),
        strict: first_palette
            .and_then(|p| p.get("strict"))
            .and_then(Value::as_bool)
            .unwrap_or(false),
        snapped_camera_pixels: snapped.0,
        snapped_label_pixels: snapped.1,
    };
    let dups: Vec<String> = seen
        .iter()
        .filter(|(_, dirs)| dirs.len() > 1)
        .map(|(f, dirs)| {
            let d: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
            format!("frame `{f}` is in {}", d.join(" and "))
        })
        .collect();
    if !dups.is_empty() {
        return Err(Error::invalid(
            "merge_bev",
            format!(
                "{} duplicated frames (their scores would count twice; merge each shard once): {}",
                dups.len(),
                dups.join("; ")
            ),
        ));
    }
    // Frames of the set in no input.
    let mut missing = Vec::new();
    if let Some(set) = &opts.set {
        let rig = Rig::load(&opts.rig)?;
        let found = discover(set, &rig.camera_names(), None)?;
        let mut all: Vec<String> = found.frames.iter().map(|f| f.name.clone()).collect();
        for p in &found.problems {
            if let Some(rest) = p.strip_prefix("frame `") {
                if p.contains("(skipped)") {
                    if let Some((name, _)) = rest.split_once('`') {
                        all.push(name.to_string());
                    }
                }
            }
        }
        sort_stems(&mut all);
        all.dedup();
        missing = all.into_iter().filter(|f| !seen.contains_key(f)).collect();
    }
    for m in &missing {
        failed.push(FrameError {
            frame: m.clone(),
            stage: Stage::Discover,
            kind: FrameErrorKind::Incomplete(format!(
                "frame `{m}`: in none of the merged outputs (missing)"
            )),
        });
    }
    // Shards of N among no input.
    let shards: Vec<Option<Shard>> = inputs
        .iter()
        .map(|x| {
            let s = x.file.get("shard")?;
            Some(Shard {
                index: s.get("index")?.as_u64()?,
                count: s.get("count")?.as_u64()?,
            })
        })
        .collect();
    let mut missing_shards = Vec::new();
    if let Some(Some(s0)) = shards.first() {
        if shards
            .iter()
            .all(|s| s.is_some_and(|s| s.count == s0.count))
        {
            for k in 0..s0.count {
                if !shards.iter().any(|s| s.is_some_and(|s| s.index == k)) {
                    missing_shards.push(Shard {
                        index: k,
                        count: s0.count,
                    });
                }
            }
        }
    }
    let scores = merged_scores(&inputs)?;
    sort_stems(&mut names);
    warnings.sort();
    let (mut seconds, mut load_seconds, mut net_ms) = (0.0, 0.0, 0.0);
    let mut processed = 0.0;
    for x in &inputs {
        let frames = f64_of(&x.summary, "frames") - f64_of(&x.file, "resumed");
        seconds += f64_of(&x.summary, "seconds");
        load_seconds += f64_of(&x.file, "load_seconds");
        net_ms += f64_of(&x.summary, "network_ms_per_frame") * frames;
        processed += frames;
    }
    let segmenter = first.file.get("segmenter").and_then(|s| {
        Some(RgbOptions {
            segmenter: PathBuf::from(s.get("model")?.as_str()?),
            class_map: PathBuf::from(s.get("class_map")?.as_str()?),
            // Absent in summaries written before the key existed (they handed one-hot).
            camera_input: s
                .get("camera_input")
                .and_then(Value::as_str)
                .and_then(CameraInput::parse),
        })
    });
    let report = RunReport {
        frames: names.len(),
        frame_names: names,
        failed,
        warnings,
        seconds,
        frames_per_s: if seconds > 0.0 {
            processed / seconds
        } else {
            0.0
        },
        load_seconds,
        network_ms_per_frame: if processed > 0.0 {
            net_ms / processed
        } else {
            0.0
        },
        scores,
        out: Some(opts.out.clone()),
        size: pair(first.summary.get("size")).unwrap_or((0, 0)),
        input_size: pair(first.summary.get("input_size")).unwrap_or((0, 0)),
        model: first
            .file
            .get("model")
            .and_then(Value::as_str)
            .map(PathBuf::from),
        segmenter,
        written: 0,
        shard: None,
        resumed: 0,
        scale_out: false,
        network_streams: 0,
        palette,
    };
    for x in &inputs {
        if outdir::is_inside(&opts.out, &x.dir) {
            return Err(Error::data(
                &opts.out,
                format!(
                    "merge output folder is the input {} or inside it; choose another --out",
                    x.dir.display()
                ),
            ));
        }
    }
    let dir = OutputDir::prepare(&opts.out, &inputs[0].dir, opts.force, false, &[])?;
    if let Some(m) = report.metrics_json() {
        outdir::write_atomic(&dir.path("metrics.json"), format!("{m}\n").as_bytes())?;
    }
    outdir::write_atomic(
        &dir.path("summary.json"),
        report.summary_file_json().as_bytes(),
    )?;
    Ok(MergeReport {
        report,
        missing,
        missing_shards,
    })
}

/// The summed scores of the inputs that have metrics.json; None when none has.
fn merged_scores(inputs: &[Input]) -> Result<Option<Scores>> {
    let mut total: Option<Scores> = None;
    for x in inputs {
        let Some(m) = &x.metrics else { continue };
        let path = x.dir.join("metrics.json");
        let classes = strings(m.get("classes"));
        let n = classes.len();
        let bad = |what: &str| {
            Error::data(
                &path,
                format!("no {what} (a metrics.json of this version of run_bev has `classes`, `ipm_confusion` and with a network `network_confusion`)"),
            )
        };
        if n == 0 {
            return Err(bad("`classes`"));
        }
        let ipm = m
            .get("ipm_confusion")
            .and_then(|v| parse_matrix(v, n))
            .ok_or_else(|| bad("`ipm_confusion`"))?;
        let network = match m.get("network") {
            Some(_) => Some(
                m.get("network_confusion")
                    .and_then(|v| parse_matrix(v, n))
                    .ok_or_else(|| bad("`network_confusion`"))?,
            ),
            None => None,
        };
        let sc = Scores {
            class_names: classes,
            frames: m.get("frames").and_then(Value::as_u64).unwrap_or(0) as usize,
            network,
            ipm,
            segmenter: None,
        };
        match &mut total {
            None => total = Some(sc),
            Some(t) => {
                if t.class_names != sc.class_names || t.network.is_some() != sc.network.is_some() {
                    return Err(Error::data(
                        &path,
                        "classes or mode differ from the first scored input",
                    ));
                }
                t.merge(&sc)?;
            }
        }
    }
    Ok(total)
}
