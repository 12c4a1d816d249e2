//! Stage 1 of a run, validation: everything checked before a frame is touched, so that a bad
//! rig, segmenter, input folder or model stops the run before any output is written. It
//! yields the read-only [`Setup`] the workers share, the frames to process, the loaded
//! network and what discovery skipped.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use super::decode::PaletteCounts;
use super::network::{BevNetwork, CameraInput};
use super::report::{FrameError, FrameErrorKind, Stage};
use super::run::{rgb_camera_folders, RunOptions, DEFAULT_IPM_SIZE};
use super::segmenter::Segmenter;
use crate::bev::frames::{discover, FrameSet};
use crate::bev::geometry::{BevGrid, CropResize};
use crate::bev::ipm::{IpmBaseline, OutputGrid};
use crate::bev::palette::Palette;
use crate::bev::rig::{Rig, STANDARD_CAMERAS};
use crate::{Error, Result};

/// IPM baselines by the camera image sizes they were built for.
type BaselineCache = Mutex<HashMap<Vec<(usize, usize)>, Arc<IpmBaseline>>>;

/// Everything fixed for a run, shared read-only by the workers.
pub(super) struct Setup {
    pub(super) rig: Rig,
    pub(super) input_palette: Palette,
    pub(super) bev_palette: Palette,
    pub(super) grid: BevGrid,
    /// Network grid (h, w): the BEV maps, labels, IPM baseline and panels.
    pub(super) size: (usize, usize),
    /// Camera input size of the network (`size` times a whole factor).
    pub(super) input_size: (usize, usize),
    /// Folder index (rig camera order) of each network camera input (front, rear, left, right).
    pub(super) net_cameras: Vec<usize>,
    pub(super) label_resize: CropResize,
    pub(super) out_grid: OutputGrid,
    /// IPM baselines by camera image sizes (built on first use of a size combination).
    baselines: BaselineCache,
    pub(super) in_classes: usize,
    pub(super) out_classes: usize,
    /// `--rgb`: camera files are RGB frames, segmented into input classes first.
    pub(super) segmenter: Option<Segmenter>,
    /// `score_segmenter`: per rig camera, the folder of its class images (the segmenter's
    /// ground truth), same file names as the photos.
    pub(super) segmenter_truth: Option<Vec<PathBuf>>,
    /// `--strict-palette`: a colour not exactly in its palette gives its frame up.
    pub(super) strict_palette: bool,
    /// What the network's camera planes hold: with a segmenter as the model's metadata says
    /// (or `--camera-input`), else the class images' one-hot.
    pub(super) camera_input: CameraInput,
    /// Pixels snapped to a palette colour within the tolerance, summed by the decode workers.
    pub(super) palette_counts: PaletteCounts,
}

impl Setup {
    pub(super) fn baseline(&self, sizes: &[(usize, usize)]) -> Result<Arc<IpmBaseline>> {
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

/// The network's sizes and class counts (or the IPM-only run's).
struct Dims {
    size: (usize, usize),
    input_size: (usize, usize),
    in_classes: usize,
    out_classes: usize,
}

/// What validation hands to the later stages.
pub(super) struct Validated {
    pub setup: Setup,
    /// The frames to process (`--limit` applied) and whether the set has labels.
    pub set: FrameSet,
    pub network: Option<BevNetwork>,
    /// Model load + compile time, seconds (0 without a model).
    pub load_seconds: f64,
    /// Frames discovery skipped, and its warnings.
    pub failed: Vec<FrameError>,
    pub warnings: Vec<String>,
}

/// Checks and loads, in this order: rig, palettes, the four standard cameras, the segmenter
/// (`--rgb`), the frame set (its skipped frames and warnings printed as `opts.log` says), the
/// model and its sizes against the palettes.
pub(super) fn validate(opts: &RunOptions) -> Result<Validated> {
    let rig = Rig::load(&opts.rig)?;
    // --strict-palette: exact colours only; else the nearest within the tolerance.
    let tolerance = if opts.strict_palette {
        0.0
    } else {
        opts.palette_tolerance
    };
    let input_palette = Palette::input_default()?.with_tolerance(tolerance)?;
    let bev_palette = Palette::bev_default()?.with_tolerance(tolerance)?;
    let net_cameras = network_cameras(&rig)?;
    // `--rgb`: the segmenter (and its class map) load first: a bad one stops the run.
    let segmenter = match &opts.rgb {
        Some(r) => Some(Segmenter::load(&r.segmenter, &r.class_map, &input_palette)?),
        None => None,
    };
    let segmenter_truth = truth_folders(opts, &rig)?;
    let (set, failed, warnings) = discover_frames(opts, &rig)?;
    let load_start = Instant::now();
    let network = match &opts.model {
        Some(m) => {
            // What the load is doing, on stderr (a machine's first load compiles and tunes).
            let progress = opts.progress.then(|| {
                let line = move |what: &str| {
                    eprintln!("[{:5.1} s] {what}", load_start.elapsed().as_secs_f64())
                };
                line(&format!("loading model {}", m.display()));
                crate::session::LoadProgress(std::sync::Arc::new(line))
            });
            Some(BevNetwork::load_with(m, &rig, progress)?)
        }
        None => None,
    };
    let load_seconds = if network.is_some() {
        load_start.elapsed().as_secs_f64()
    } else {
        0.0
    };
    let dims = check_dims(
        network.as_ref(),
        opts.ipm_size,
        &input_palette,
        &bev_palette,
    )?;
    let camera_input = match (&opts.rgb, &opts.model, &network) {
        (Some(r), Some(m), Some(_)) => match r.camera_input {
            Some(c) => c,
            None => CameraInput::of_model(m)?,
        },
        _ => CameraInput::OneHot,
    };
    let grid = BevGrid::from_drone(&rig.drone);
    let setup = Setup {
        label_resize: CropResize::new(grid.height, grid.width, dims.size.0, dims.size.1)?,
        out_grid: OutputGrid::network(&grid, dims.size.0, dims.size.1)?,
        rig,
        input_palette,
        bev_palette,
        grid,
        size: dims.size,
        input_size: dims.input_size,
        net_cameras,
        baselines: Mutex::new(HashMap::new()),
        in_classes: dims.in_classes,
        out_classes: dims.out_classes,
        segmenter,
        segmenter_truth,
        strict_palette: opts.strict_palette,
        camera_input,
        palette_counts: PaletteCounts::default(),
    };
    Ok(Validated {
        setup,
        set,
        network,
        load_seconds,
        failed,
        warnings,
    })
}

/// `score_segmenter`: the class-image folder of each rig camera. The photos must then be in
/// `<camera>-rgb/`, since `<camera>/` holds the truth they are scored against.
fn truth_folders(opts: &RunOptions, rig: &Rig) -> Result<Option<Vec<PathBuf>>> {
    if !(opts.score_segmenter && opts.rgb.is_some()) {
        return Ok(None);
    }
    let mut out = Vec::new();
    for cam in rig.camera_names() {
        let (truth, photos) = (opts.input.join(cam), opts.input.join(format!("{cam}-rgb")));
        if !photos.is_dir() || !truth.is_dir() {
            return Err(Error::data(
                if photos.is_dir() { &truth } else { &photos },
                format!(
                    "scoring the segmenter needs camera `{cam}`'s photos in {cam}-rgb/ and its \
                     class images in {cam}/ (a split of make_dataset --rgb)"
                ),
            ));
        }
        out.push(truth);
    }
    Ok(Some(out))
}

/// Folder index (rig camera order) of each network camera input (front, rear, left, right).
fn network_cameras(rig: &Rig) -> Result<Vec<usize>> {
    let camera_names = rig.camera_names();
    STANDARD_CAMERAS
        .iter()
        .map(|name| {
            camera_names
                .iter()
                .position(|c| c == name)
                .ok_or_else(|| Error::Config {
                    file: rig.dir.clone(),
                    key: name.to_string(),
                    msg: "run_bev needs the four standard cameras front, rear, left, right".into(),
                })
        })
        .collect()
}

/// The frame set (`--limit` applied), with the frames discovery skipped and its warnings,
/// printed to stderr as `opts.log` says.
fn discover_frames(
    opts: &RunOptions,
    rig: &Rig,
) -> Result<(FrameSet, Vec<FrameError>, Vec<String>)> {
    let camera_names = rig.camera_names();
    let folders = match &opts.rgb {
        Some(_) => rgb_camera_folders(&opts.input, &camera_names),
        None => camera_names.iter().map(|c| c.to_string()).collect(),
    };
    let folder_refs: Vec<&str> = folders.iter().map(String::as_str).collect();
    let mut set = discover(&opts.input, &folder_refs, opts.sync_tolerance_ms)?;
    let (mut failed, warnings) = classify_problems(&set);
    // `--shard`: this shard's frames (and skipped frames) only, before `--limit`.
    if let Some(shard) = opts.shard {
        set.frames.retain(|f| shard.contains(&f.name));
        failed.retain(|f| shard.contains(&f.frame));
    }
    if opts.log.errors() {
        for f in &failed {
            eprintln!("{}", f.log_line());
        }
    }
    if opts.log.warnings() {
        for w in &warnings {
            eprintln!("warning: {w}");
        }
    }
    if let Some(n) = opts.limit {
        set.frames.truncate(n);
    }
    Ok((set, failed, warnings))
}

/// Splits discovery problems into skipped frames and warnings. Discovery reports them as
/// text (`frame `NAME`: ... (skipped)`); this is the one place that reads it, and the skipped
/// frame keeps discovery's line as it is.
fn classify_problems(set: &FrameSet) -> (Vec<FrameError>, Vec<String>) {
    let mut failed = Vec::new();
    let mut warnings = Vec::new();
    for p in &set.problems {
        if p.contains("(skipped)") {
            let frame = p
                .strip_prefix("frame `")
                .and_then(|r| r.split('`').next())
                .unwrap_or("")
                .to_string();
            failed.push(FrameError {
                frame,
                stage: Stage::Discover,
                kind: FrameErrorKind::Incomplete(p.clone()),
            });
        } else {
            warnings.push(p.clone());
        }
    }
    (failed, warnings)
}

/// The network's sizes (an IPM-only run: `ipm_size` or [`DEFAULT_IPM_SIZE`]), checked
/// against the palettes.
fn check_dims(
    network: Option<&BevNetwork>,
    ipm_size: Option<(usize, usize)>,
    input_palette: &Palette,
    bev_palette: &Palette,
) -> Result<Dims> {
    let dims = match network {
        Some(n) => Dims {
            size: n.size,
            input_size: n.input_size,
            in_classes: n.in_classes,
            out_classes: n.out_classes,
        },
        None => {
            let size = ipm_size.unwrap_or(DEFAULT_IPM_SIZE);
            Dims {
                size,
                input_size: size,
                in_classes: input_palette.num_classes(),
                out_classes: bev_palette.num_classes(),
            }
        }
    };
    check_classes(
        "camera inputs have",
        dims.in_classes,
        input_palette,
        "input",
        true,
    )?;
    let fits = dims.out_classes <= 255;
    check_classes(
        "output `logits` has",
        dims.out_classes,
        bev_palette,
        "BEV",
        fits,
    )?;
    Ok(dims)
}

/// The model's class count `got` (`what`: which tensor) against the `which` palette; `fits`:
/// any other limit on it holds.
fn check_classes(what: &str, got: usize, palette: &Palette, which: &str, fits: bool) -> Result<()> {
    if got == palette.num_classes() && fits {
        return Ok(());
    }
    Err(Error::invalid(
        "model",
        format!(
            "{what} {got} classes, the {which} palette {} has {}",
            palette.file.display(),
            palette.num_classes()
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discovery_skips_are_frame_errors_and_the_rest_warnings() {
        let set = FrameSet {
            problems: vec![
                "frame `12` (front/12.png): no image within 5 ms in rear/ (skipped)".into(),
                "frame `13`: no label bev+occlusion/13.png".into(),
                "rear/14.png: matched no front frame within 5 ms (unused)".into(),
            ],
            ..FrameSet::default()
        };
        let (failed, warnings) = classify_problems(&set);
        assert_eq!(failed.len(), 1);
        assert_eq!(
            (failed[0].frame.as_str(), failed[0].stage),
            ("12", Stage::Discover)
        );
        assert_eq!(failed[0].message(), set.problems[0]);
        assert_eq!(failed[0].log_line(), format!("error: {}", set.problems[0]));
        assert_eq!(warnings, set.problems[1..]);
    }
}
