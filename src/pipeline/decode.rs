//! The decode stage of the worker pipeline: one frame's images (PNG or JPEG) -> palette classes (`--rgb`:
//! segmented from the RGB frame) -> crop + resize to the network grid -> one-hot planes at the
//! network's input size, the IPM baseline and the label, into a recycled [`Slot`]. With a
//! segmenter and a network that takes probabilities ([`CameraInput::Probabilities`]) the
//! network's planes are the segmenter's softmax at the input grid's pixels instead of the
//! one-hot; the class images (panel, IPM baseline, segmenter score) are the argmax either way.

use std::collections::HashMap;
use std::path::Path;

use super::network::CameraInput;
use super::segmenter::SegScratch;
use super::validate::Setup;
use super::workers::Slot;
use crate::bev::frames::Frame;
use crate::bev::geometry::CropResize;
use crate::bev::imageio::{decode_rgb8, read_rgb8, RgbImage};
use crate::bev::metrics::ConfusionMatrix;
use crate::bev::palette::Palette;
use crate::{Error, Result};

/// Per decode worker: reused scratch and crop/resize tables.
#[derive(Default)]
pub(super) struct DecodeScratch {
    native: Vec<Vec<u8>>,
    /// Keyed by (source h, w, target h, w).
    resizers: HashMap<(usize, usize, usize, usize), CropResize>,
    /// A camera's classes at the network's input size when that differs from the grid.
    input_cams: Vec<u8>,
    /// `--rgb`: the decoded RGB frames and the segmenter's buffers.
    rgb: Vec<Vec<u8>>,
    seg: SegScratch,
    /// `score_segmenter`: a camera's class image (the segmenter's truth), input classes.
    truth: Vec<u8>,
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

/// Which image a palette encodes: the camera frames (input palette) or the label (BEV).
#[derive(Clone, Copy)]
pub(super) enum Which {
    Camera,
    Label,
}

/// Pixels snapped to a palette colour, per [`Which`]. Atomics, so that the decode workers add
/// to them straight from the shared setup (integer sums: the totals do not depend on the
/// thread count or order).
#[derive(Default)]
pub(super) struct PaletteCounts {
    camera: std::sync::atomic::AtomicU64,
    label: std::sync::atomic::AtomicU64,
}

impl PaletteCounts {
    fn add(&self, which: Which, n: usize) {
        if n > 0 {
            let c = match which {
                Which::Camera => &self.camera,
                Which::Label => &self.label,
            };
            c.fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
        }
    }

    /// (camera pixels, label pixels) snapped so far.
    pub(super) fn totals(&self) -> (u64, u64) {
        let get = |c: &std::sync::atomic::AtomicU64| c.load(std::sync::atomic::Ordering::Relaxed);
        (get(&self.camera), get(&self.label))
    }
}

/// Palette-encodes `img` (from `path`) into `out` with the run's palette for `which`. Pixels
/// snapped to a palette colour within the tolerance are counted in `setup.palette_counts`.
fn encode_classes(
    setup: &Setup,
    which: Which,
    path: &Path,
    img: &RgbImage,
    out: &mut Vec<u8>,
    warnings: &mut Vec<String>,
) -> Result<()> {
    let (palette, naming) = match which {
        Which::Camera => (&setup.input_palette, INPUT_PALETTE),
        Which::Label => (&setup.bev_palette, ("BEV", "those cells are not scored")),
    };
    let snapped = encode_with(
        palette,
        naming,
        setup.strict_palette,
        path,
        img,
        out,
        warnings,
    )?;
    setup.palette_counts.add(which, snapped);
    Ok(())
}

/// Palette-encodes `img` into `out`; returns the pixels snapped within the tolerance. Pixels
/// outside the palette are a warning naming the palette `name` and their `effect`, or with
/// `strict` (`--strict-palette`) an error that gives the frame up.
fn encode_with(
    palette: &Palette,
    (name, effect): (&str, &str),
    strict: bool,
    path: &Path,
    img: &RgbImage,
    out: &mut Vec<u8>,
    warnings: &mut Vec<String>,
) -> Result<usize> {
    let n = palette.encode_classes_counted(&img.data, out)?;
    let total = img.width * img.height;
    if n.unknown > 0 && strict {
        return Err(Error::data(
            path,
            format!(
                "{} of {total} pixels have colours that are not exactly in the {name} palette \
                 ({}); --strict-palette refuses them",
                n.unknown,
                palette.file.display()
            ),
        ));
    }
    if n.unknown > 0 {
        warnings.push(format!(
            "{}: {} of {total} pixels have colours outside the {name} palette ({}); {effect}",
            path.display(),
            n.unknown,
            palette.file.display()
        ));
    }
    Ok(n.snapped)
}

/// Decodes `frame` into `slot`: its cameras, the IPM baseline and its label.
pub(super) fn decode_frame(
    setup: &Setup,
    frame: &Frame,
    slot: &mut Slot,
    scratch: &mut DecodeScratch,
) -> Result<()> {
    let sizes = read_cameras(setup, frame, slot, scratch)?;
    camera_planes(setup, &sizes, slot, scratch)?;
    // The IPM baseline from the native class images, on the network grid.
    let baseline = setup.baseline(&sizes)?;
    slot.ipm.resize(setup.size.0 * setup.size.1, 0);
    let refs: Vec<&[u8]> = scratch.native.iter().map(Vec::as_slice).collect();
    baseline.run(&refs, &mut slot.ipm)?;
    read_label(setup, frame, slot, scratch)
}

/// Each camera's classes at its native size into `scratch.native` (`--rgb`: segmented, the
/// RGB frame kept in `scratch.rgb`); the native sizes (h, w).
fn read_cameras(
    setup: &Setup,
    frame: &Frame,
    slot: &mut Slot,
    scratch: &mut DecodeScratch,
) -> Result<Vec<(usize, usize)>> {
    let ncam = frame.camera_paths.len();
    scratch.native.resize_with(ncam, Vec::new);
    let mut sizes = Vec::with_capacity(ncam);
    scratch.rgb.resize_with(ncam, Vec::new);
    if setup.segmenter_truth.is_some() {
        let c = setup.input_palette.num_classes();
        let m = slot.seg_conf.get_or_insert_with(|| ConfusionMatrix::new(c));
        m.counts.fill(0);
        m.ignored = 0;
    }
    for (k, path) in frame.camera_paths.iter().enumerate() {
        let img = read_rgb8(path)?;
        check_pixels(&img, path)?;
        if let Some(seg) = &setup.segmenter {
            seg.segment(&img, &mut scratch.seg, &mut scratch.native[k])
                .map_err(|e| Error::data(path, format!("segmenter: {e}")))?;
            if soft_input(setup) {
                // Now, while the scratch still holds this frame's logits.
                if let Some(n) = setup.net_cameras.iter().position(|&i| i == k) {
                    let (c, in_plane) = (setup.in_classes, setup.input_size.0 * setup.input_size.1);
                    slot.one_hot
                        .resize(setup.net_cameras.len() * c * in_plane, 0.0);
                    let cr = resizer(
                        &mut scratch.resizers,
                        (img.height, img.width),
                        setup.input_size,
                    )?;
                    seg.probabilities_into(
                        &mut scratch.seg,
                        &cr.src_rows,
                        &cr.src_cols,
                        c,
                        &mut slot.one_hot[n * c * in_plane..(n + 1) * c * in_plane],
                    )
                    .map_err(|e| Error::data(path, format!("segmenter: {e}")))?;
                }
            }
            if let Some(dirs) = &setup.segmenter_truth {
                score_segmenter(setup, &dirs[k], path, &img, slot, scratch, k)?;
            }
            sizes.push((img.height, img.width));
            scratch.rgb[k] = img.data;
            continue;
        }
        encode_classes(
            setup,
            Which::Camera,
            path,
            &img,
            &mut scratch.native[k],
            &mut slot.warnings,
        )?;
        sizes.push((img.height, img.width));
    }
    Ok(sizes)
}

/// Adds camera `k`'s segmentation (`scratch.native[k]`, from the photo `photo`) against its
/// class image in `dir` (same file name) to the frame's segmenter confusion. Class-image
/// pixels outside the input palette are not scored.
fn score_segmenter(
    setup: &Setup,
    dir: &Path,
    photo: &Path,
    img: &RgbImage,
    slot: &mut Slot,
    scratch: &mut DecodeScratch,
    k: usize,
) -> Result<()> {
    let path = dir.join(photo.file_name().unwrap_or_default());
    let truth = read_rgb8(&path)?;
    if (truth.height, truth.width) != (img.height, img.width) {
        return Err(Error::data(
            &path,
            format!(
                "class image is {}x{} (WxH), its photo {} is {}x{}",
                truth.width,
                truth.height,
                photo.display(),
                img.width,
                img.height
            ),
        ));
    }
    encode_with(
        &setup.input_palette,
        ("input", "those pixels do not score the segmenter"),
        setup.strict_palette,
        &path,
        &truth,
        &mut scratch.truth,
        &mut slot.warnings,
    )?;
    if let Some(m) = slot.seg_conf.as_mut() {
        m.add(&scratch.native[k], &scratch.truth)?;
    }
    Ok(())
}

/// Camera classes on the network grid (the panel), then the one-hot planes at the network's
/// input size (resized from the native image again when that differs).
fn camera_planes(
    setup: &Setup,
    sizes: &[(usize, usize)],
    slot: &mut Slot,
    scratch: &mut DecodeScratch,
) -> Result<()> {
    let (h, w) = setup.size;
    let (ih, iw) = setup.input_size;
    let in_plane = ih * iw;
    let c = setup.in_classes;
    // Probabilities: the planes were written by `read_cameras`.
    let soft = soft_input(setup);
    slot.cams.resize_with(setup.net_cameras.len(), Vec::new);
    if !soft {
        slot.one_hot
            .resize(setup.net_cameras.len() * c * in_plane, 0.0);
        slot.one_hot.fill(0.0);
    }
    for (n, &k) in setup.net_cameras.iter().enumerate() {
        let (sh, sw) = sizes[k];
        let cr = resizer(&mut scratch.resizers, (sh, sw), (h, w))?;
        cr.apply_into(&scratch.native[k], &mut slot.cams[n])?;
        if setup.segmenter.is_some() {
            slot.rgb_cams.resize_with(setup.net_cameras.len(), Vec::new);
            cr.apply_interleaved(&scratch.rgb[k], 3, &mut slot.rgb_cams[n])?;
        }
        if soft {
            continue;
        }
        let classes: &[u8] = if setup.input_size == setup.size {
            &slot.cams[n]
        } else {
            resizer(&mut scratch.resizers, (sh, sw), setup.input_size)?
                .apply_into(&scratch.native[k], &mut scratch.input_cams)?;
            &scratch.input_cams
        };
        let base = n * c * in_plane;
        one_hot_into(classes, c, &mut slot.one_hot[base..base + c * in_plane]);
    }
    Ok(())
}

/// Whether the network's camera planes are the segmenter's probabilities (else one-hot).
fn soft_input(setup: &Setup) -> bool {
    setup.segmenter.is_some() && setup.camera_input == CameraInput::Probabilities
}

/// How the input palette is named in a frame's warning, and what becomes of unknown colours.
const INPUT_PALETTE: (&str, &str) = ("input", "they encode to all-zero one-hot");

/// A decoded camera image must have pixels (the crop/resize divides by its size).
fn check_pixels(img: &RgbImage, path: &Path) -> Result<()> {
    if img.width == 0 || img.height == 0 {
        return Err(Error::data(path, "image has no pixels"));
    }
    Ok(())
}

/// Class indices (one per pixel) -> `c` one-hot planes in `out` (zeroed by the caller; a class
/// outside the palette leaves its pixel all zero).
fn one_hot_into(classes: &[u8], c: usize, out: &mut [f32]) {
    let plane = classes.len();
    for (i, &cls) in classes.iter().enumerate() {
        if (cls as usize) < c {
            out[cls as usize * plane + i] = 1.0;
        }
    }
}

/// One camera image's bytes through the decode stage's steps, without a run's set-up:
/// decoded (the format guessed from the content; `path` names it in errors), checked,
/// palette-encoded, cropped and resized to `size` (h, w) and one-hot encoded into `out`
/// (`palette.num_classes()` planes). Returns the frame warnings. The stage runs the same steps
/// with recycled buffers (`read_cameras`, `camera_planes`); the fuzz targets `camera_png` and
/// `camera_jpeg` run this (`internals::fuzzing`).
pub(crate) fn camera_one_hot(
    bytes: &[u8],
    path: &Path,
    palette: &Palette,
    size: (usize, usize),
    out: &mut Vec<f32>,
) -> Result<Vec<String>> {
    let img = decode_rgb8(bytes, path)?;
    check_pixels(&img, path)?;
    let mut native = Vec::new();
    let mut warnings = Vec::new();
    encode_with(
        palette,
        INPUT_PALETTE,
        false,
        path,
        &img,
        &mut native,
        &mut warnings,
    )?;
    let mut classes = Vec::new();
    CropResize::new(img.height, img.width, size.0, size.1)?.apply_into(&native, &mut classes)?;
    let c = palette.num_classes();
    out.clear();
    out.resize(c * size.0 * size.1, 0.0);
    one_hot_into(&classes, c, out);
    Ok(warnings)
}

/// The label, native BEV grid -> network grid (same crop and resize as the notes).
fn read_label(
    setup: &Setup,
    frame: &Frame,
    slot: &mut Slot,
    scratch: &mut DecodeScratch,
) -> Result<()> {
    slot.has_label = false;
    let Some(path) = &frame.label else {
        return Ok(());
    };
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
    encode_classes(setup, Which::Label, path, &img, native, &mut slot.warnings)?;
    setup.label_resize.apply_into(native, &mut slot.label)?;
    slot.has_label = true;
    Ok(())
}
