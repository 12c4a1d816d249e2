//! Writing a generated dataset in the Cam2BEV layout:
//! `OUT/{train,val,test}/{<camera>...,bev+occlusion}/<name>.png`, the same names in every
//! folder of a split, numbered globally (`000000.png`, ...) in frame order.

use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder, RgbImage};
use rayon::prelude::*;

use super::classes::NUM_CLASSES;
use super::photo::Lighting;
use super::render::Renderer;
use super::scene::Scene;
use crate::{Error, Result};

/// The split folders, in order.
pub const SPLITS: [&str; 3] = ["train", "val", "test"];

/// The label folder of every split.
pub const LABEL_DIR: &str = "bev+occlusion";

/// Suffix of the photo-like camera folders (`front-rgb`, ...), written with `--rgb`.
pub const RGB_SUFFIX: &str = "-rgb";

/// What to generate.
#[derive(Debug, Clone)]
pub struct DatasetOptions {
    pub out: PathBuf,
    pub frames: u64,
    pub seed: u64,
    /// Shares of train, val, test (non-negative, positive sum; need not sum to 1).
    pub split: [f64; 3],
    /// Allow writing into a non-empty `out` (its train/val/test folders are replaced).
    pub force: bool,
    /// Also write photo-like renders to `<camera>-rgb/` beside each camera folder.
    pub rgb: bool,
}

/// What was generated.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// Frames per split (train, val, test).
    pub counts: [u64; 3],
    /// BEV label pixels per class over all frames.
    pub class_pixels: [u64; NUM_CLASSES],
}

impl DatasetSummary {
    /// Pixel share of each class (0..1).
    pub fn class_shares(&self) -> [f64; NUM_CLASSES] {
        let total: u64 = self.class_pixels.iter().sum();
        let mut out = [0.0; NUM_CLASSES];
        if total > 0 {
            for (o, &c) in out.iter_mut().zip(&self.class_pixels) {
                *o = c as f64 / total as f64;
            }
        }
        out
    }
}

/// Parses `a,b,c`: three non-negative finite numbers with a positive sum.
pub fn parse_split(text: &str) -> Result<[f64; 3]> {
    let bad = |msg: String| Error::invalid("--split", msg);
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(bad(format!(
            "expected three shares `train,val,test` (e.g. 0.8,0.1,0.1), got `{text}`"
        )));
    }
    let mut out = [0.0; 3];
    for (i, p) in parts.iter().enumerate() {
        let v: f64 = p
            .parse()
            .map_err(|_| bad(format!("`{p}` ({} share) is not a number", SPLITS[i])))?;
        if !v.is_finite() || v < 0.0 {
            return Err(bad(format!(
                "the {} share must be a non-negative number, got `{p}`",
                SPLITS[i]
            )));
        }
        out[i] = v;
    }
    if !(out.iter().sum::<f64>() > 0.0) {
        return Err(bad(format!(
            "the shares must have a positive sum, got `{text}`"
        )));
    }
    check_split(out)
}

/// Checks split shares: three non-negative finite numbers with a positive sum.
pub fn check_split(split: [f64; 3]) -> Result<[f64; 3]> {
    for (i, v) in split.iter().enumerate() {
        if !v.is_finite() || *v < 0.0 {
            return Err(Error::invalid(
                "--split",
                format!(
                    "the {} share must be a non-negative number, got {v}",
                    SPLITS[i]
                ),
            ));
        }
    }
    if !(split.iter().sum::<f64>() > 0.0) {
        return Err(Error::invalid(
            "--split",
            format!("the shares must have a positive sum, got {split:?}"),
        ));
    }
    Ok(split)
}

/// Frames per split: cumulative rounding, so the counts add up to `n` and each is within
/// one frame of its exact share. Train gets round(n·a/s) frames, val
/// round(n·(a+b)/s) - train, test the rest (s = a + b + c; halves round away from zero).
pub fn split_counts(n: u64, split: [f64; 3]) -> [u64; 3] {
    let s: f64 = split.iter().sum();
    let c1 = ((n as f64) * split[0] / s).round().min(n as f64) as u64;
    let c2 = ((n as f64) * (split[0] + split[1]) / s)
        .round()
        .min(n as f64) as u64;
    let c2 = c2.max(c1);
    [c1, c2 - c1, n - c2]
}

/// The split that frame `index` goes into.
pub fn split_of(index: u64, counts: [u64; 3]) -> usize {
    if index < counts[0] {
        0
    } else if index < counts[0] + counts[1] {
        1
    } else {
        2
    }
}

/// File name of frame `index`.
pub fn frame_name(index: u64) -> String {
    format!("{index:06}.png")
}

/// Checks the options and prepares `out` (refuses to touch a non-empty folder without
/// `force`). Returns the split counts.
pub fn prepare_output(opts: &DatasetOptions) -> Result<[u64; 3]> {
    if opts.frames == 0 {
        return Err(Error::invalid("--frames", "must be at least 1"));
    }
    let split = check_split(opts.split)?;
    let out = &opts.out;
    if out.exists() {
        if !out.is_dir() {
            return Err(Error::invalid(
                format!("--out {}", out.display()),
                "exists and is not a folder",
            ));
        }
        let non_empty = fs::read_dir(out)
            .map_err(|e| Error::io(out, e))?
            .next()
            .is_some();
        if non_empty && !opts.force {
            return Err(Error::invalid(
                format!("--out {}", out.display()),
                "exists and is not empty; refusing to overwrite (pass --force to replace its train/val/test folders)",
            ));
        }
        if opts.force {
            for s in SPLITS {
                let d = out.join(s);
                if d.is_dir() {
                    fs::remove_dir_all(&d).map_err(|e| Error::io(&d, e))?;
                }
            }
        }
    }
    Ok(split_counts(opts.frames, split))
}

/// Encodes an RGB8 PNG (fast compression: the images are flat colour regions).
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>> {
    let mut bytes = Vec::with_capacity(img.as_raw().len() / 8);
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Sub)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            ExtendedColorType::Rgb8,
        )
        .map_err(|e| Error::invalid("png encoder", e.to_string()))?;
    Ok(bytes)
}

/// Writes `bytes` to `path` through a temporary file, so a crash never leaves a
/// truncated PNG under the final name.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("png.tmp");
    {
        let f = fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let mut w = BufWriter::new(f);
        std::io::Write::write_all(&mut w, bytes).map_err(|e| Error::io(&tmp, e))?;
        std::io::Write::flush(&mut w).map_err(|e| Error::io(&tmp, e))?;
    }
    fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Generates and writes the whole dataset (frames in parallel on the rayon pool; the
/// bytes do not depend on the thread count). `progress` is called once per written frame.
pub fn write_dataset(
    renderer: &Renderer,
    opts: &DatasetOptions,
    progress: impl Fn() + Sync,
) -> Result<DatasetSummary> {
    let counts = prepare_output(opts)?;
    let mut folders: Vec<String> = renderer.camera_names().to_vec();
    folders.push(LABEL_DIR.to_string());
    if opts.rgb {
        folders.extend(
            renderer
                .camera_names()
                .iter()
                .map(|c| format!("{c}{RGB_SUFFIX}")),
        );
    }
    for (si, s) in SPLITS.iter().enumerate() {
        if counts[si] == 0 {
            continue;
        }
        for f in &folders {
            let d = opts.out.join(s).join(f);
            fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        }
    }
    let pixels: Vec<AtomicU64> = (0..NUM_CLASSES).map(|_| AtomicU64::new(0)).collect();
    let first_error: Mutex<Option<(u64, Error)>> = Mutex::new(None);
    (0..opts.frames).into_par_iter().for_each(|index| {
        if first_error.lock().map(|e| e.is_some()).unwrap_or(true) {
            return;
        }
        let result = (|| -> Result<()> {
            let scene = Scene::random(opts.seed, index);
            let lighting = opts.rgb.then(|| Lighting::random(opts.seed, index));
            let frame = renderer.render_with(&scene, lighting.as_ref());
            let split_dir = opts.out.join(SPLITS[split_of(index, counts)]);
            let name = frame_name(index);
            for (img, folder) in frame
                .cameras
                .iter()
                .chain(std::iter::once(&frame.bev))
                .chain(frame.rgb.iter())
                .zip(&folders)
            {
                write_atomic(&split_dir.join(folder).join(&name), &encode_png(img)?)?;
            }
            for (a, c) in pixels.iter().zip(frame.class_counts()) {
                a.fetch_add(c, Ordering::Relaxed);
            }
            Ok(())
        })();
        match result {
            Ok(()) => progress(),
            Err(e) => {
                if let Ok(mut slot) = first_error.lock() {
                    // Keep the error of the lowest frame, so the message is reproducible.
                    if slot.as_ref().is_none_or(|(i, _)| index < *i) {
                        *slot = Some((index, e));
                    }
                }
            }
        }
    });
    if let Some((_, e)) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    let mut class_pixels = [0u64; NUM_CLASSES];
    for (o, a) in class_pixels.iter_mut().zip(&pixels) {
        *o = a.load(Ordering::Relaxed);
    }
    Ok(DatasetSummary {
        counts,
        class_pixels,
    })
}
