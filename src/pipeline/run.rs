//! The frame engine shared by run_bev and evaluate:
//!
//!   decode workers (N threads)    read the PNGs, palette-encode (`--rgb`: segment the RGB
//!                                 frame instead), crop + resize to the network grid, one-hot,
//!                                 IPM baseline, label
//!   network stage (caller thread) one session run per frame, as soon as a frame is decoded
//!   encode workers (N threads)    argmax, scores, palette PNG, panel PNG (atomic writes)
//!
//! Frames travel between the stages in recycled buffers (a fixed pool of `2N + 2`), so the
//! steady state allocates nothing per frame beyond the PNG codec's own buffers, and the
//! network stage never waits on the disk while decoded frames are queued. A frame whose files
//! cannot be used is named and skipped; every other frame is still processed.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::channel;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::network::BevNetwork;
use super::outdir::{self, OutputDir};
use super::panel::{Panel, PanelContent, PanelLayout};
use super::scores::{json_f64, json_str, Scores};
use super::segmenter::{SegScratch, Segmenter};
use crate::bev::frames::{discover, Frame, FrameSet, LABEL_DIR};
use crate::bev::geometry::{BevGrid, CropResize};
use crate::bev::imageio::read_rgb8;
use crate::bev::ipm::{IpmBaseline, OutputGrid};
use crate::bev::metrics::ConfusionMatrix;
use crate::bev::palette::Palette;
use crate::bev::rig::{Rig, STANDARD_CAMERAS};
use crate::{Error, Result};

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
}

/// The RGB front end: which segmenter and class map (see [`super::segmenter`]).
#[derive(Debug, Clone)]
pub struct RgbOptions {
    pub segmenter: PathBuf,
    pub class_map: PathBuf,
}

impl Default for RgbOptions {
    /// The shipped segmenter and its identity class map.
    fn default() -> Self {
        RgbOptions {
            segmenter: super::segmenter::default_segmenter(),
            class_map: super::segmenter::default_class_map(),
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

/// The shipped sample set.
pub fn default_input() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/data"))
}

/// A frame that was not processed, and why (naming the file).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFailure {
    pub frame: String,
    pub message: String,
}

#[derive(Debug, Clone)]
pub struct RunReport {
    /// Frames processed (outputs written when there is an output folder).
    pub frames: usize,
    /// Names of the processed frames, in set order.
    pub frame_names: Vec<String>,
    /// Frames skipped: missing in a camera, unreadable or unusable files.
    pub failed: Vec<FrameFailure>,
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

    /// metrics.json: `{"frames": N, "network": {"miou", "iou"}, "ipm": {..}}`.
    pub fn metrics_json(&self) -> Option<String> {
        let sc = self.scores.as_ref()?;
        let mut f = vec![format!("\"frames\": {}", sc.frames)];
        if let Some(n) = &sc.network {
            f.push(format!("\"network\": {}", sc.matrix_json(n)));
        }
        f.push(format!("\"ipm\": {}", sc.matrix_json(&sc.ipm)));
        Some(format!("{{{}}}", f.join(", ")))
    }

    fn summary_file_json(&self) -> String {
        let failed: Vec<String> = self
            .failed
            .iter()
            .map(|x| {
                format!(
                    "{{\"frame\": {}, \"error\": {}}}",
                    json_str(&x.frame),
                    json_str(&x.message)
                )
            })
            .collect();
        let warnings: Vec<String> = self.warnings.iter().map(|w| json_str(w)).collect();
        let names: Vec<String> = self.frame_names.iter().map(|w| json_str(w)).collect();
        format!(
            "{{\"summary\": {},\n \"model\": {},\n \"segmenter\": {},\n \"load_seconds\": {},\n \"frame_names\": [{}],\n \"failed\": [{}],\n \"warnings\": [{}]}}\n",
            self.summary_json(),
            self.model.as_ref().map(|m| json_str(&m.display().to_string())).unwrap_or("null".into()),
            self.segmenter.as_ref().map(|r| format!(
                "{{\"model\": {}, \"class_map\": {}}}",
                json_str(&r.segmenter.display().to_string()),
                json_str(&r.class_map.display().to_string())
            )).unwrap_or("null".into()),
            json_f64(self.load_seconds),
            names.join(", "),
            failed.join(",\n  "),
            warnings.join(",\n  ")
        )
    }
}

/// Everything fixed for a run, shared read-only by the workers.
struct Setup {
    rig: Rig,
    input_palette: Palette,
    bev_palette: Palette,
    grid: BevGrid,
    /// Network grid (h, w): the BEV maps, labels, IPM baseline and panels.
    size: (usize, usize),
    /// Camera input size of the network (`size` times a whole factor).
    input_size: (usize, usize),
    /// Folder index (rig camera order) of each network camera input (front, rear, left, right).
    net_cameras: Vec<usize>,
    label_resize: CropResize,
    out_grid: OutputGrid,
    /// IPM baselines by camera image sizes (built on first use of a size combination).
    baselines: Mutex<HashMap<Vec<(usize, usize)>, Arc<IpmBaseline>>>,
    in_classes: usize,
    out_classes: usize,
    /// `--rgb`: camera files are RGB frames, segmented into input classes first.
    segmenter: Option<Segmenter>,
}

impl Setup {
    fn baseline(&self, sizes: &[(usize, usize)]) -> Result<Arc<IpmBaseline>> {
        let mut map = self
            .baselines
            .lock()
            .map_err(|_| Error::invalid("IPM baseline", "cache poisoned"))?;
        if let Some(b) = map.get(sizes) {
            return Ok(b.clone());
        }
        let b = Arc::new(IpmBaseline::new(
            &self.rig,
            self.out_grid.clone(),
            Some(sizes),
            &self.input_palette,
            &self.bev_palette,
        )?);
        map.insert(sizes.to_vec(), b.clone());
        Ok(b)
    }
}

/// One frame's buffers; a fixed number of these circulate through the stages.
#[derive(Default)]
struct Slot {
    index: usize,
    name: String,
    /// Network input: [cameras][C][H][W] (the network's camera input size).
    one_hot: Vec<f32>,
    /// Per network camera, input classes on the network grid (for the panel).
    cams: Vec<Vec<u8>>,
    /// `--rgb`: per network camera, the RGB frame on the network grid (RGB8, for the panel).
    rgb_cams: Vec<Vec<u8>>,
    ipm: Vec<u8>,
    label: Vec<u8>,
    has_label: bool,
    logits: Vec<f32>,
    net: Vec<u8>,
    rgb: Vec<u8>,
    png: Vec<u8>,
    warnings: Vec<String>,
    error: Option<String>,
    network_ms: f64,
}

/// Per decode worker: reused scratch and crop/resize tables.
#[derive(Default)]
struct DecodeScratch {
    native: Vec<Vec<u8>>,
    /// Keyed by (source h, w, target h, w).
    resizers: HashMap<(usize, usize, usize, usize), CropResize>,
    /// A camera's classes at the network's input size when that differs from the grid.
    input_cams: Vec<u8>,
    /// `--rgb`: the decoded RGB frames and the segmenter's buffers.
    rgb: Vec<Vec<u8>>,
    seg: SegScratch,
}

/// The crop/resize table from `src` to `dst` (h, w), built on first use.
fn resizer(
    tables: &mut HashMap<(usize, usize, usize, usize), CropResize>,
    src: (usize, usize),
    dst: (usize, usize),
) -> Result<&mut CropResize> {
    Ok(match tables.entry((src.0, src.1, dst.0, dst.1)) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => {
            e.insert(CropResize::new(src.0, src.1, dst.0, dst.1)?)
        }
    })
}

fn decode_frame(
    setup: &Setup,
    frame: &Frame,
    slot: &mut Slot,
    scratch: &mut DecodeScratch,
) -> Result<()> {
    let (h, w) = setup.size;
    let ncam = frame.camera_paths.len();
    scratch.native.resize_with(ncam, Vec::new);
    let mut sizes = Vec::with_capacity(ncam);
    scratch.rgb.resize_with(ncam, Vec::new);
    for (k, path) in frame.camera_paths.iter().enumerate() {
        let img = read_rgb8(path)?;
        if img.width == 0 || img.height == 0 {
            return Err(Error::data(path, "image has no pixels"));
        }
        if let Some(seg) = &setup.segmenter {
            seg.segment(&img, &mut scratch.seg, &mut scratch.native[k])
                .map_err(|e| Error::data(path, format!("segmenter: {e}")))?;
            sizes.push((img.height, img.width));
            scratch.rgb[k] = img.data;
            continue;
        }
        let unknown = setup
            .input_palette
            .encode_classes(&img.data, &mut scratch.native[k])?;
        if unknown > 0 {
            slot.warnings.push(format!(
                "{}: {unknown} of {} pixels have colours outside the input palette ({}); they encode to all-zero one-hot",
                path.display(),
                img.width * img.height,
                setup.input_palette.file.display()
            ));
        }
        sizes.push((img.height, img.width));
    }
    // Camera classes on the network grid (the panel), then the one-hot planes at the
    // network's input size (resized from the native image again when that differs).
    let plane = h * w;
    let (ih, iw) = setup.input_size;
    let in_plane = ih * iw;
    let c = setup.in_classes;
    slot.cams.resize_with(setup.net_cameras.len(), Vec::new);
    slot.one_hot
        .resize(setup.net_cameras.len() * c * in_plane, 0.0);
    slot.one_hot.fill(0.0);
    for (n, &k) in setup.net_cameras.iter().enumerate() {
        let (sh, sw) = sizes[k];
        let cr = resizer(&mut scratch.resizers, (sh, sw), (h, w))?;
        cr.apply_into(&scratch.native[k], &mut slot.cams[n])?;
        if setup.segmenter.is_some() {
            slot.rgb_cams.resize_with(setup.net_cameras.len(), Vec::new);
            cr.apply_interleaved(&scratch.rgb[k], 3, &mut slot.rgb_cams[n])?;
        }
        let classes: &[u8] = if setup.input_size == setup.size {
            &slot.cams[n]
        } else {
            resizer(&mut scratch.resizers, (sh, sw), setup.input_size)?
                .apply_into(&scratch.native[k], &mut scratch.input_cams)?;
            &scratch.input_cams
        };
        let base = n * c * in_plane;
        for (i, &cls) in classes.iter().enumerate() {
            if (cls as usize) < c {
                slot.one_hot[base + cls as usize * in_plane + i] = 1.0;
            }
        }
    }
    // The IPM baseline from the native class images, on the network grid.
    let baseline = setup.baseline(&sizes)?;
    slot.ipm.resize(plane, 0);
    let refs: Vec<&[u8]> = scratch.native.iter().map(Vec::as_slice).collect();
    baseline.run(&refs, &mut slot.ipm)?;
    // The label, native BEV grid -> network grid (same crop and resize as the notes).
    slot.has_label = false;
    if let Some(path) = &frame.label {
        let img = read_rgb8(path)?;
        if (img.height, img.width) != (setup.grid.height, setup.grid.width) {
            return Err(Error::data(
                path,
                format!(
                    "label is {}x{} (WxH); the rig's BEV grid is {}x{}",
                    img.width, img.height, setup.grid.width, setup.grid.height
                ),
            ));
        }
        let native = &mut scratch.native[0];
        let unknown = setup.bev_palette.encode_classes(&img.data, native)?;
        if unknown > 0 {
            slot.warnings.push(format!(
                "{}: {unknown} of {} pixels have colours outside the BEV palette ({}); those cells are not scored",
                path.display(),
                img.width * img.height,
                setup.bev_palette.file.display()
            ));
        }
        setup.label_resize.apply_into(native, &mut slot.label)?;
        slot.has_label = true;
    }
    Ok(())
}

/// Per encode worker: scores and a frame-level matrix for the panel caption.
struct EncodeState {
    scores: Scores,
    /// This frame's matrices (network, IPM), added to `scores` once its files are written.
    frame_net: ConfusionMatrix,
    frame_ipm: ConfusionMatrix,
    written: usize,
    best: Vec<f32>,
}

/// Index of the largest of K planes per cell (first on ties): logits [K][hw] -> `out` [hw];
/// `best` is scratch.
pub fn argmax_into(logits: &[f32], k: usize, best: &mut Vec<f32>, out: &mut Vec<u8>) {
    let hw = if k == 0 { 0 } else { logits.len() / k };
    out.clear();
    out.resize(hw, 0);
    if k == 0 {
        return;
    }
    best.clear();
    best.extend_from_slice(&logits[..hw]);
    for c in 1..k {
        let plane = &logits[c * hw..(c + 1) * hw];
        for i in 0..hw {
            if plane[i] > best[i] {
                best[i] = plane[i];
                out[i] = c as u8;
            }
        }
    }
}

fn encode_frame(
    setup: &Setup,
    out: Option<(&OutputDir, Option<&Panel>)>,
    has_net: bool,
    slot: &mut Slot,
    st: &mut EncodeState,
) -> Result<()> {
    if has_net {
        argmax_into(&slot.logits, setup.out_classes, &mut st.best, &mut slot.net);
    }
    if slot.has_label {
        st.frame_ipm.counts.fill(0);
        st.frame_ipm.ignored = 0;
        st.frame_ipm.add(&slot.ipm, &slot.label)?;
        st.frame_net.counts.fill(0);
        st.frame_net.ignored = 0;
        if has_net {
            st.frame_net.add(&slot.net, &slot.label)?;
        }
    }
    write_outputs(setup, out, has_net, slot, st)?;
    if slot.has_label {
        st.scores.frames += 1;
        st.scores.ipm.merge(&st.frame_ipm)?;
        if let Some(n) = st.scores.network.as_mut() {
            n.merge(&st.frame_net)?;
        }
    }
    Ok(())
}

fn write_outputs(
    setup: &Setup,
    out: Option<(&OutputDir, Option<&Panel>)>,
    has_net: bool,
    slot: &mut Slot,
    st: &mut EncodeState,
) -> Result<()> {
    let (h, w) = setup.size;
    let Some((dir, panel)) = out else {
        return Ok(());
    };
    let (sub, map) = if has_net {
        ("bev", &slot.net)
    } else {
        ("ipm", &slot.ipm)
    };
    setup.bev_palette.decode(map, &mut slot.rgb);
    let path = dir.path(sub).join(format!("{}.png", slot.name));
    outdir::write_png(&path, w, h, &slot.rgb, &mut slot.png)?;
    st.written += 1;
    if let Some(panel) = panel {
        let names: Vec<&str> = setup
            .net_cameras
            .iter()
            .map(|&k| setup.rig.cameras[k].name.as_str())
            .collect();
        let cams: Vec<(&str, &[u8])> = names
            .iter()
            .zip(&slot.cams)
            .map(|(n, c)| (*n, c.as_slice()))
            .collect();
        let ipm_frame = if slot.has_label {
            format!("IPM BASELINE  MIOU {:.1}", st.frame_ipm.miou())
        } else {
            "IPM BASELINE".to_string()
        };
        let content = PanelContent {
            rgb: if setup.segmenter.is_some() {
                slot.rgb_cams.iter().map(Vec::as_slice).collect()
            } else {
                Vec::new()
            },
            cameras: cams,
            ipm: &slot.ipm,
            network: has_net.then_some(slot.net.as_slice()),
            label: slot.has_label.then_some(slot.label.as_slice()),
            network_caption: if slot.has_label && has_net {
                format!("NETWORK  MIOU {:.1}", st.frame_net.miou())
            } else {
                "NETWORK".into()
            },
            ipm_caption: ipm_frame,
        };
        panel.render(&content, &mut slot.rgb);
        let path = dir.path("panels").join(format!("{}.png", slot.name));
        outdir::write_png(
            &path,
            panel.layout.width,
            panel.layout.height,
            &slot.rgb,
            &mut slot.png,
        )?;
        st.written += 1;
    }
    Ok(())
}

fn worker_count(threads: usize) -> usize {
    if threads > 0 {
        return threads.min(64);
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(2)
        .clamp(1, 8)
}

/// Splits discovery problems into skipped frames (failures) and warnings.
fn classify_problems(set: &FrameSet) -> (Vec<FrameFailure>, Vec<String>) {
    let mut failed = Vec::new();
    let mut warnings = Vec::new();
    for p in &set.problems {
        if p.contains("(skipped)") {
            let frame = p
                .strip_prefix("frame `")
                .and_then(|r| r.split('`').next())
                .unwrap_or("")
                .to_string();
            failed.push(FrameFailure {
                frame,
                message: p.clone(),
            });
        } else {
            warnings.push(p.clone());
        }
    }
    (failed, warnings)
}

/// Runs the network (or only the IPM baseline) over a set. Errors that stop the whole run
/// (no such folder, bad rig, model, output folder refused) are `Err`; per-frame problems are
/// in the report, and the run goes on.
pub fn run(opts: &RunOptions) -> Result<RunReport> {
    let rig = Rig::load(&opts.rig)?;
    let input_palette = Palette::input_default()?;
    let bev_palette = Palette::bev_default()?;
    let camera_names: Vec<&str> = rig.camera_names();
    let mut net_cameras = Vec::new();
    for name in STANDARD_CAMERAS {
        net_cameras.push(
            camera_names
                .iter()
                .position(|c| *c == name)
                .ok_or_else(|| Error::Config {
                    file: rig.dir.clone(),
                    key: name.into(),
                    msg: "run_bev needs the four standard cameras front, rear, left, right".into(),
                })?,
        );
    }
    // `--rgb`: the segmenter (and its class map) load first: a bad one stops the run.
    let segmenter = match &opts.rgb {
        Some(r) => Some(Segmenter::load(&r.segmenter, &r.class_map, &input_palette)?),
        None => None,
    };
    let folders = match &opts.rgb {
        Some(_) => rgb_camera_folders(&opts.input, &camera_names),
        None => camera_names.iter().map(|c| c.to_string()).collect(),
    };
    let folder_refs: Vec<&str> = folders.iter().map(String::as_str).collect();
    let set = discover(&opts.input, &folder_refs, opts.sync_tolerance_ms)?;
    let (mut failed, mut warnings) = classify_problems(&set);
    if opts.log != Log::Off {
        for f in &failed {
            eprintln!("error: {}", f.message);
        }
    }
    if opts.log == Log::All {
        for w in &warnings {
            eprintln!("warning: {w}");
        }
    }
    let mut frames: Vec<&Frame> = set.frames.iter().collect();
    if let Some(n) = opts.limit {
        frames.truncate(n);
    }

    let load_start = Instant::now();
    let mut network = match &opts.model {
        Some(m) => Some(BevNetwork::load(m, &rig)?),
        None => None,
    };
    let load_seconds = if network.is_some() {
        load_start.elapsed().as_secs_f64()
    } else {
        0.0
    };
    let (size, input_size, in_classes, out_classes) = match &network {
        Some(n) => (n.size, n.input_size, n.in_classes, n.out_classes),
        None => {
            let size = opts.ipm_size.unwrap_or(DEFAULT_IPM_SIZE);
            (
                size,
                size,
                input_palette.num_classes(),
                bev_palette.num_classes(),
            )
        }
    };
    if in_classes != input_palette.num_classes() {
        return Err(Error::invalid(
            "model",
            format!(
                "camera inputs have {in_classes} classes, the input palette {} has {}",
                input_palette.file.display(),
                input_palette.num_classes()
            ),
        ));
    }
    if out_classes != bev_palette.num_classes() || out_classes > 255 {
        return Err(Error::invalid(
            "model",
            format!(
                "output `logits` has {out_classes} classes, the BEV palette {} has {}",
                bev_palette.file.display(),
                bev_palette.num_classes()
            ),
        ));
    }
    let grid = BevGrid::from_drone(&rig.drone);
    let label_resize = CropResize::new(grid.height, grid.width, size.0, size.1)?;
    let out_grid = OutputGrid::network(&grid, size.0, size.1)?;

    let out_dir = match &opts.output {
        Some(o) => {
            let subdirs: &[&str] = match (network.is_some(), o.panels) {
                (true, true) => &["bev", "panels"],
                (true, false) => &["bev"],
                (false, true) => &["ipm", "panels"],
                (false, false) => &["ipm"],
            };
            Some(OutputDir::prepare(
                &o.dir,
                &opts.input,
                o.force,
                o.replace_own,
                subdirs,
            )?)
        }
        None => None,
    };
    let panel = match &opts.output {
        Some(o) if o.panels => Some(Panel::new(
            if segmenter.is_some() {
                PanelLayout::with_rgb_row(size.0, size.1)
            } else {
                PanelLayout::new(size.0, size.1)
            },
            &input_palette,
            &bev_palette,
        )),
        _ => None,
    };
    let class_names = bev_palette.class_names().to_vec();
    let setup = Setup {
        rig,
        input_palette,
        bev_palette,
        grid,
        size,
        input_size,
        net_cameras,
        label_resize,
        out_grid,
        baselines: Mutex::new(HashMap::new()),
        in_classes,
        out_classes,
        segmenter,
    };

    let workers = worker_count(opts.threads);
    let bar = if opts.progress {
        let pb = indicatif::ProgressBar::new(frames.len() as u64);
        pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} frames  {per_sec}  eta {eta}",
        ) {
            pb.set_style(style);
        }
        pb
    } else {
        indicatif::ProgressBar::hidden()
    };
    let log = |msg: &str, warning: bool| {
        if opts.log == Log::All || (opts.log == Log::Errors && !warning) {
            bar.suspend(|| eprintln!("{msg}"));
        }
    };

    let has_net = network.is_some();
    let next = AtomicUsize::new(0);
    let (free_tx, free_rx) = channel::<Slot>();
    for _ in 0..2 * workers + 2 {
        let _ = free_tx.send(Slot::default());
    }
    let free_rx = Mutex::new(free_rx);
    let (decoded_tx, decoded_rx) = channel::<Slot>();
    let (encode_tx, encode_rx) = channel::<Slot>();
    let encode_rx = Mutex::new(encode_rx);
    let results: Mutex<Vec<(usize, String, Option<String>)>> = Mutex::new(Vec::new());
    let start = Instant::now();
    let mut net_ms_total = 0.0;
    let mut net_runs = 0usize;

    let encoded: Vec<Result<EncodeState>> =
        std::thread::scope(|s| {
            // Decode workers.
            let mut decoders = Vec::new();
            for _ in 0..workers {
                let (setup, frames, next, free_rx, decoded_tx) =
                    (&setup, &frames, &next, &free_rx, decoded_tx.clone());
                decoders.push(s.spawn(move || {
                    let mut scratch = DecodeScratch::default();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= frames.len() {
                            break;
                        }
                        let slot = free_rx.lock().ok().and_then(|rx| rx.recv().ok());
                        let Some(mut slot) = slot else { break };
                        slot.index = i;
                        slot.name.clear();
                        slot.name.push_str(&frames[i].name);
                        slot.warnings.clear();
                        slot.error = None;
                        slot.network_ms = 0.0;
                        if let Err(e) = decode_frame(setup, frames[i], &mut slot, &mut scratch) {
                            slot.error = Some(e.to_string());
                        }
                        if decoded_tx.send(slot).is_err() {
                            break;
                        }
                    }
                }));
            }
            drop(decoded_tx);
            // Encode workers.
            let mut handles = Vec::new();
            for _ in 0..workers {
                let (setup, encode_rx, free_tx, results, out_dir, panel, bar, log) = (
                    &setup,
                    &encode_rx,
                    free_tx.clone(),
                    &results,
                    &out_dir,
                    &panel,
                    &bar,
                    &log,
                );
                let class_names = class_names.clone();
                handles.push(s.spawn(move || -> Result<EncodeState> {
                    let n = class_names.len();
                    let mut st = EncodeState {
                        scores: Scores::new(class_names, has_net),
                        frame_net: ConfusionMatrix::new(n),
                        frame_ipm: ConfusionMatrix::new(n),
                        written: 0,
                        best: Vec::new(),
                    };
                    loop {
                        let slot = encode_rx.lock().ok().and_then(|rx| rx.recv().ok());
                        let Some(mut slot) = slot else { break };
                        for w in &slot.warnings {
                            log(&format!("warning: {w}"), true);
                        }
                        if slot.error.is_none() {
                            let out = out_dir.as_ref().map(|d| (d, panel.as_ref()));
                            if let Err(e) = encode_frame(setup, out, has_net, &mut slot, &mut st) {
                                slot.error = Some(e.to_string());
                            }
                        }
                        if let Some(e) = &slot.error {
                            log(&format!("error: frame `{}` skipped: {e}", slot.name), false);
                        }
                        if let Ok(mut r) = results.lock() {
                            r.push((slot.index, slot.name.clone(), slot.error.clone()));
                            for w in &slot.warnings {
                                r.push((usize::MAX, w.clone(), None));
                            }
                        }
                        bar.inc(1);
                        let _ = free_tx.send(slot);
                    }
                    Ok(st)
                }));
            }
            // Only the encoders return slots: when they are gone, the decoders must not wait.
            drop(free_tx);
            // The network stage, on this thread: frames in the order they finish decoding.
            for mut slot in decoded_rx.iter() {
                if slot.error.is_none() {
                    if let Some(net) = network.as_mut() {
                        let t = Instant::now();
                        match net.run(&slot.one_hot, &mut slot.logits) {
                            Ok(()) => {
                                slot.network_ms = t.elapsed().as_secs_f64() * 1e3;
                                net_ms_total += slot.network_ms;
                                net_runs += 1;
                            }
                            Err(e) => slot.error = Some(format!("network: {e}")),
                        }
                    }
                }
                if encode_tx.send(slot).is_err() {
                    break;
                }
            }
            drop(encode_tx);
            let mut results: Vec<Result<EncodeState>> = Vec::new();
            for d in decoders {
                if d.join().is_err() {
                    results.push(Err(Error::invalid("run_bev", "a decode worker panicked")));
                }
            }
            for h in handles {
                results.push(h.join().unwrap_or_else(|_| {
                    Err(Error::invalid("run_bev", "an encode worker panicked"))
                }));
            }
            results
        });
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();

    let mut scores = Scores::new(class_names, has_net);
    let mut written = 0;
    for st in encoded {
        let st = st?;
        scores.merge(&st.scores)?;
        written += st.written;
    }
    let mut results = results
        .into_inner()
        .map_err(|_| Error::invalid("run_bev", "results poisoned"))?;
    results.sort_by(|a, b| a.0.cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
    let mut frame_names = Vec::new();
    for (i, name, err) in results {
        match (i, err) {
            (usize::MAX, _) => warnings.push(name),
            (_, Some(message)) => failed.push(FrameFailure {
                frame: name,
                message,
            }),
            (_, None) => frame_names.push(name),
        }
    }
    let processed = frame_names.len();
    let report = RunReport {
        frames: processed,
        frame_names,
        failed,
        warnings,
        seconds,
        frames_per_s: if seconds > 0.0 {
            processed as f64 / seconds
        } else {
            0.0
        },
        load_seconds,
        network_ms_per_frame: if net_runs > 0 {
            net_ms_total / net_runs as f64
        } else {
            0.0
        },
        scores: (set.has_labels && scores.frames > 0).then_some(scores),
        out: out_dir.as_ref().map(|d| d.root.clone()),
        size,
        input_size,
        model: opts.model.clone(),
        segmenter: opts.rgb.clone(),
        written,
    };
    if let Some(dir) = &out_dir {
        if let Some(m) = report.metrics_json() {
            outdir::write_atomic(&dir.path("metrics.json"), format!("{m}\n").as_bytes())?;
        }
        outdir::write_atomic(
            &dir.path("summary.json"),
            report.summary_file_json().as_bytes(),
        )?;
    }
    Ok(report)
}

/// Whether a set folder has labels (for callers that need them).
pub fn has_label_dir(dir: &Path) -> bool {
    dir.join(LABEL_DIR).is_dir()
}
