//! Discovery of a Cam2BEV-layout set: `DIR/<camera>/*.png` (or `.jpg` / `.jpeg`, as photo
//! and labelling tools write them) for every rig camera, plus an
//! optional label folder `DIR/bev+occlusion/`. Frames are matched across cameras by file
//! stem; with a sync tolerance, numeric stems (timestamps in ms) are matched to the
//! nearest stem of the reference camera (the first one) within the tolerance.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The label folder of a Cam2BEV set.
pub const LABEL_DIR: &str = "bev+occlusion";

#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The reference camera's file stem.
    pub name: String,
    /// One image per camera, in the order of the camera names given to [`discover`].
    pub camera_paths: Vec<PathBuf>,
    pub label: Option<PathBuf>,
}

#[derive(Debug, Clone, Default)]
pub struct FrameSet {
    pub dir: PathBuf,
    pub frames: Vec<Frame>,
    /// Human-readable problems, each naming the frame and the file or folder concerned
    /// (a frame missing in some camera, an unmatched timestamp, a missing label).
    pub problems: Vec<String>,
    /// Whether the set has a label folder.
    pub has_labels: bool,
}

/// The image files a set may hold: PNG, and JPEG as cameras and labelling tools write it.
pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// Image files of a folder by stem. Two files of one stem (`0001.png` and `0001.jpg`) are an
/// error naming both: which one is the frame is not ours to guess.
fn list_images(dir: &Path) -> Result<BTreeMap<String, PathBuf>> {
    let mut out: BTreeMap<String, PathBuf> = BTreeMap::new();
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        if let (Some(stem), true) = (image_stem(&path), path.is_file()) {
            if let Some(other) = out.insert(stem.to_string(), path.clone()) {
                let (a, b) = if other < path {
                    (other, path.clone())
                } else {
                    (path.clone(), other)
                };
                return Err(Error::data(
                    dir,
                    format!(
                        "{} and {} are both frame `{stem}`; keep one",
                        file_name(&a),
                        file_name(&b)
                    ),
                ));
            }
        }
    }
    Ok(out)
}

/// The frame stem of a file name that discovery takes: an [`IMAGE_EXTENSIONS`] file (any
/// case), UTF-8, not hidden.
pub fn image_stem(path: &Path) -> Option<&str> {
    let is_image = path
        .extension()
        .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x)));
    let stem = path.file_stem().and_then(|s| s.to_str())?;
    (is_image && !stem.starts_with('.')).then_some(stem)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Orders stems numerically when they all are numbers, else by name.
pub fn sort_stems(stems: &mut [String]) {
    if stems.iter().all(|s| s.parse::<f64>().is_ok()) {
        stems.sort_by(|a, b| {
            let (x, y) = (
                a.parse::<f64>().unwrap_or(0.0),
                b.parse::<f64>().unwrap_or(0.0),
            );
            x.total_cmp(&y).then_with(|| a.cmp(b))
        });
    } else {
        stems.sort();
    }
}

/// Discovers the frames of `dir` for `cameras` (folder names, rig order). A missing camera
/// folder or a set with no frame at all is an error; frames missing in some camera are
/// skipped and named in `problems`. `sync_tolerance_ms`: match numeric stems within this
/// many milliseconds instead of by exact name.
pub fn discover(dir: &Path, cameras: &[&str], sync_tolerance_ms: Option<f64>) -> Result<FrameSet> {
    if cameras.is_empty() {
        return Err(Error::invalid("frame discovery", "no cameras given"));
    }
    if !dir.is_dir() {
        return Err(Error::data(dir, "input set folder does not exist"));
    }
    let mut files = Vec::with_capacity(cameras.len());
    for cam in cameras {
        let d = dir.join(cam);
        if !d.is_dir() {
            return Err(Error::data(
                &d,
                format!("camera folder `{cam}/` missing (a Cam2BEV set has one folder per camera)"),
            ));
        }
        files.push(list_images(&d)?);
    }
    let label_dir = dir.join(LABEL_DIR);
    let labels = if label_dir.is_dir() {
        Some(list_images(&label_dir)?)
    } else {
        None
    };
    match_frames(dir, cameras, &files, labels.as_ref(), sync_tolerance_ms)
}

/// The matching half of [`discover`], on listings already made (per camera, rig order, and
/// the label folder's: stem -> file, as [`image_stem`] takes them): no file system access, so
/// the fuzz target `frame_discovery` drives it with arbitrary names and timestamps.
pub fn match_frames(
    dir: &Path,
    cameras: &[&str],
    files: &[BTreeMap<String, PathBuf>],
    labels: Option<&BTreeMap<String, PathBuf>>,
    sync_tolerance_ms: Option<f64>,
) -> Result<FrameSet> {
    if cameras.is_empty() || files.len() != cameras.len() {
        return Err(Error::invalid(
            "frame discovery",
            format!("{} cameras, {} listings", cameras.len(), files.len()),
        ));
    }
    let mut set = FrameSet {
        dir: dir.to_path_buf(),
        has_labels: labels.is_some(),
        ..Default::default()
    };
    match sync_tolerance_ms {
        None => match_exact(&mut set, cameras, files, labels),
        Some(t) => {
            if !(t >= 0.0) || !t.is_finite() {
                return Err(Error::invalid(
                    "--sync-tolerance-ms",
                    format!("must be a finite number >= 0, got {t}"),
                ));
            }
            match_nearest(&mut set, cameras, files, labels, t)?
        }
    }
    if set.frames.is_empty() {
        let mut msg = format!(
            "no complete frame (a PNG or JPEG with the same name in each of {})",
            cameras.join("/, ")
        );
        msg.push('/');
        if !set.problems.is_empty() {
            msg.push_str(&format!("; {}", set.problems.join("; ")));
        }
        return Err(Error::data(dir, msg));
    }
    Ok(set)
}

fn match_exact(
    set: &mut FrameSet,
    cameras: &[&str],
    files: &[BTreeMap<String, PathBuf>],
    labels: Option<&BTreeMap<String, PathBuf>>,
) {
    let mut stems: Vec<String> = files.iter().flat_map(|f| f.keys().cloned()).collect();
    stems.sort();
    stems.dedup();
    sort_stems(&mut stems);
    for stem in stems {
        let missing: Vec<&str> = cameras
            .iter()
            .zip(files)
            .filter(|(_, f)| !f.contains_key(&stem))
            .map(|(c, _)| *c)
            .collect();
        if !missing.is_empty() {
            set.problems.push(format!(
                "frame `{stem}`: missing in {} (skipped)",
                missing
                    .iter()
                    .map(|c| format!("{c}/{stem}.png"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            continue;
        }
        let label = labels.and_then(|l| l.get(&stem).cloned());
        if labels.is_some() && label.is_none() {
            set.problems
                .push(format!("frame `{stem}`: no label {LABEL_DIR}/{stem}.png"));
        }
        let camera_paths = files.iter().map(|f| f[&stem].clone()).collect();
        set.frames.push(Frame {
            name: stem,
            camera_paths,
            label,
        });
    }
}

/// Parses every stem of a folder as a timestamp; error naming the first file that is not.
fn timestamps(map: &BTreeMap<String, PathBuf>) -> Result<Vec<(f64, String)>> {
    let mut v = Vec::with_capacity(map.len());
    for (stem, path) in map {
        let t: f64 = stem
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| {
                Error::data(
                    path,
                    "a sync tolerance needs numeric file names (timestamps in ms)",
                )
            })?;
        v.push((t, stem.clone()));
    }
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(v)
}

/// Index of the entry nearest to `t` among those not yet used, within `tol`.
fn nearest(list: &[(f64, String)], used: &[bool], t: f64, tol: f64) -> Option<usize> {
    let start = list.partition_point(|(x, _)| *x < t - tol);
    let mut best: Option<(f64, usize)> = None;
    for (i, (x, _)) in list.iter().enumerate().skip(start) {
        if *x > t + tol {
            break;
        }
        let d = (x - t).abs();
        if !used[i] && best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, i));
        }
    }
    best.map(|(_, i)| i)
}

fn match_nearest(
    set: &mut FrameSet,
    cameras: &[&str],
    files: &[BTreeMap<String, PathBuf>],
    labels: Option<&BTreeMap<String, PathBuf>>,
    tol: f64,
) -> Result<()> {
    let lists: Vec<Vec<(f64, String)>> = files.iter().map(timestamps).collect::<Result<_>>()?;
    let label_list = labels.map(timestamps).transpose()?;
    let mut used: Vec<Vec<bool>> = lists.iter().map(|l| vec![false; l.len()]).collect();
    let mut label_used = label_list.as_ref().map(|l| vec![false; l.len()]);
    for (t, stem) in lists[0].clone() {
        let mut picks = vec![None; cameras.len()];
        for (c, list) in lists.iter().enumerate().skip(1) {
            picks[c] = nearest(list, &used[c], t, tol);
        }
        let missing: Vec<&str> = (1..cameras.len())
            .filter(|&c| picks[c].is_none())
            .map(|c| cameras[c])
            .collect();
        if !missing.is_empty() {
            set.problems.push(format!(
                "frame `{stem}` ({}/{stem}.png): no image within {tol} ms in {} (skipped)",
                cameras[0],
                missing
                    .iter()
                    .map(|c| format!("{c}/"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            continue;
        }
        let mut camera_paths = vec![files[0][&stem].clone()];
        for c in 1..cameras.len() {
            let i = picks[c].unwrap_or(0);
            used[c][i] = true;
            camera_paths.push(files[c][&lists[c][i].1].clone());
        }
        let mut label = None;
        if let (Some(ll), Some(lu)) = (label_list.as_ref(), label_used.as_mut()) {
            match nearest(ll, lu, t, tol) {
                Some(i) => {
                    lu[i] = true;
                    label = labels.and_then(|l| l.get(&ll[i].1)).cloned();
                }
                None => set.problems.push(format!(
                    "frame `{stem}`: no label within {tol} ms in {LABEL_DIR}/"
                )),
            }
        }
        set.frames.push(Frame {
            name: stem,
            camera_paths,
            label,
        });
    }
    for c in 1..cameras.len() {
        for (i, (_, stem)) in lists[c].iter().enumerate() {
            if !used[c][i] {
                set.problems.push(format!(
                    "{}/{}: matched no {} frame within {tol} ms (unused)",
                    cameras[c],
                    file_name(&files[c][stem]),
                    cameras[0]
                ));
            }
        }
    }
    Ok(())
}
