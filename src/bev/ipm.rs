//! The classic IPM ("homography") baseline, CPU version (the reference twin of the GPU
//! baseline in [`super::ipm_gpu`], which warps with the same f32 homographies).
//!
//! For every output cell and camera: take the ground point at the cell centre, project it
//! into the camera with P (= the inverse IPM), and read the class of the nearest camera
//! pixel. A camera covers the cell when the point is in front of it (third component > 0),
//! the nearest pixel lies inside the image, the pixel's colour is in the palette, and the
//! cell is in the camera's half-space. Cameras are pasted in rig order (front, rear, left,
//! right, ...), a covered cell overwriting. Coverage is tracked explicitly, so black
//! "obstacle" pixels are kept; cells no camera covers get the BEV class `occluded`.
//!
//! Output grids: the native BEV grid, or a network grid h x w. A network cell (i, j) is
//! the centre of the cell of the cropped and resized BEV (see [`CropResize`]): native BEV
//! point u = col0 + (i + 0.5)·crop_w/w - 0.5, v = row0 + (j + 0.5)·crop_h/h - 0.5, which lies
//! inside the native pixel that the nearest label resize picks for that cell.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::DMat3;

use super::frames::{discover, FrameSet};
use super::geometry::{image_to_bev, in_half_space, BevGrid, CameraModel, CropResize};
use super::imageio::{read_rgb8, write_png_rgb8};
use super::palette::{Palette, UNKNOWN};
use super::rig::Rig;
use crate::{Error, Result};

/// "No source pixel" in a sample table.
pub const NO_SAMPLE: u32 = u32::MAX;

/// Where each output cell of the baseline grid lies in the native BEV grid.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputGrid {
    pub h: usize,
    pub w: usize,
    /// Native BEV column of output column i: u = col0 + (i + 0.5)·sx - 0.5.
    pub col0: f64,
    pub sx: f64,
    /// Native BEV row of output row j: v = row0 + (j + 0.5)·sy - 0.5.
    pub row0: f64,
    pub sy: f64,
}

impl OutputGrid {
    /// The native BEV grid itself.
    pub fn native(grid: &BevGrid) -> OutputGrid {
        OutputGrid {
            h: grid.height,
            w: grid.width,
            col0: 0.0,
            sx: 1.0,
            row0: 0.0,
            sy: 1.0,
        }
    }

    /// The network grid h x w (crop to aspect h/w, then resize).
    pub fn network(grid: &BevGrid, h: usize, w: usize) -> Result<OutputGrid> {
        let cr = CropResize::new(grid.height, grid.width, h, w)?;
        Ok(OutputGrid {
            h,
            w,
            col0: cr.col0 as f64,
            sx: cr.crop_w as f64 / w as f64,
            row0: cr.row0 as f64,
            sy: cr.crop_h as f64 / h as f64,
        })
    }

    /// Native BEV pixel coordinates (u, v) of the centre of output cell (i, j).
    pub fn native_point(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.col0 + (i as f64 + 0.5) * self.sx - 0.5,
            self.row0 + (j as f64 + 0.5) * self.sy - 0.5,
        )
    }

    /// Output cell -> native BEV pixel as a homography (the affine map of `native_point`).
    pub fn to_native(&self) -> DMat3 {
        super::geometry::from_rows([
            [self.sx, 0.0, self.col0 + 0.5 * self.sx - 0.5],
            [0.0, self.sy, self.row0 + 0.5 * self.sy - 0.5],
            [0.0, 0.0, 1.0],
        ])
    }
}

/// The baseline for one rig, output grid and set of camera image sizes. All geometry is
/// precomputed into per-camera sample tables; a frame is then pure table lookups.
#[derive(Debug, Clone)]
pub struct IpmBaseline {
    pub out: OutputGrid,
    pub camera_names: Vec<String>,
    /// (height, width) of each camera's input image.
    pub camera_sizes: Vec<(usize, usize)>,
    /// Per camera, the row-major 3x3 homography from normalized output coordinates to
    /// normalized input-image coordinates (torch `grid_sample` convention, align_corners =
    /// false), as f32: exactly what the GPU warp is given.
    pub homographies: Vec<[f32; 9]>,
    /// Per camera, per output cell: 1 when the cell is in the camera's half-space.
    pub half_space: Vec<Vec<u8>>,
    /// Per camera, per output cell (row-major): source pixel index or [`NO_SAMPLE`]
    /// (behind, outside the image, or outside the half-space).
    pub tables: Vec<Vec<u32>>,
    /// Input class -> BEV class (by colour: input "sky" is BEV "obstacle").
    pub class_map: Vec<u8>,
    /// The BEV class of uncovered cells (`occluded`).
    pub fill: u8,
}

impl IpmBaseline {
    /// `camera_sizes`: the (height, width) of the images that will be fed per camera; None =
    /// each camera's native size. An image of another size than the camera's native size is
    /// taken as a plain resize of the full native image (pixel centres scaled).
    pub fn new(
        rig: &Rig,
        out: OutputGrid,
        camera_sizes: Option<&[(usize, usize)]>,
        input: &Palette,
        bev: &Palette,
    ) -> Result<IpmBaseline> {
        let grid = BevGrid::from_drone(&rig.drone);
        let models: Vec<CameraModel> = rig.cameras.iter().map(CameraModel::new).collect();
        let sizes: Vec<(usize, usize)> = match camera_sizes {
            Some(s) if s.len() != models.len() => {
                return Err(Error::invalid(
                    "IPM baseline",
                    format!("{} camera sizes for {} rig cameras", s.len(), models.len()),
                ))
            }
            Some(s) => s.to_vec(),
            None => models.iter().map(|m| (m.height, m.width)).collect(),
        };
        let class_map = input.class_map_to(bev)?;
        let fill = bev.class_index("occluded").ok_or_else(|| Error::Config {
            file: bev.file.clone(),
            key: "occluded".into(),
            msg: "the BEV palette needs an `occluded` class for cells no camera sees".into(),
        })? as u8;
        let mut tables = Vec::with_capacity(models.len());
        let mut homographies = Vec::with_capacity(models.len());
        let mut half_space = Vec::with_capacity(models.len());
        for (cam, &(hi, wi)) in models.iter().zip(&sizes) {
            if hi == 0 || wi == 0 {
                return Err(Error::invalid(
                    format!("camera `{}`", cam.name),
                    "input image size is zero",
                ));
            }
            image_to_bev(cam, &grid)?; // names the camera when degenerate
            let h = normalized_homography(cam, &grid, &out, hi, wi);
            let mask = half_space_mask(cam, &grid, &out);
            tables.push(sample_table(&h, &mask, &out, hi, wi));
            homographies.push(h);
            half_space.push(mask);
        }
        Ok(IpmBaseline {
            out,
            camera_names: models.iter().map(|m| m.name.clone()).collect(),
            camera_sizes: sizes,
            homographies,
            half_space,
            tables,
            class_map,
            fill,
        })
    }

    pub fn cells(&self) -> usize {
        self.out.h * self.out.w
    }

    /// One frame: per camera an input class map (palette indices, UNKNOWN allowed) of that
    /// camera's size -> BEV class map (`out`, length h·w).
    pub fn run(&self, cameras: &[&[u8]], out: &mut [u8]) -> Result<()> {
        self.check(cameras, out.len())?;
        out.fill(self.fill);
        for (table, img) in self.tables.iter().zip(cameras) {
            for (o, &src) in out.iter_mut().zip(table) {
                if src != NO_SAMPLE {
                    let k = img[src as usize];
                    if k != UNKNOWN {
                        *o = self.class_map.get(k as usize).copied().unwrap_or(self.fill);
                    }
                }
            }
        }
        Ok(())
    }

    pub(crate) fn check(&self, cameras: &[&[u8]], out_len: usize) -> Result<()> {
        if cameras.len() != self.tables.len() {
            return Err(Error::invalid(
                "IPM baseline",
                format!(
                    "{} camera images for {} cameras",
                    cameras.len(),
                    self.tables.len()
                ),
            ));
        }
        for ((img, &(h, w)), name) in cameras
            .iter()
            .zip(&self.camera_sizes)
            .zip(&self.camera_names)
        {
            if img.len() != h * w {
                return Err(Error::shape(
                    "IPM baseline",
                    format!("camera `{name}`"),
                    format!("{h}x{w} pixels"),
                    format!("{} pixels", img.len()),
                ));
            }
        }
        if out_len != self.cells() {
            return Err(Error::shape(
                "IPM baseline",
                "output",
                format!("{}x{} cells", self.out.h, self.out.w),
                format!("{out_len}"),
            ));
        }
        Ok(())
    }
}

/// Normalized output -> normalized input homography of one camera (row-major f32):
/// N_in · S_in · (P·M) · A_out · N_out⁻¹, where N_out⁻¹ turns a normalized output position
/// into the output cell index (centre = (2i + 1)/w - 1), A_out the cell into a native BEV
/// pixel ([`OutputGrid::to_native`]), P·M the BEV pixel into a native camera pixel, S_in
/// scales native camera pixels to the input image (centre-aligned), and N_in normalizes.
/// Every factor but P·M has last row (0, 0, 1), so the third component keeps the depth sign.
pub fn normalized_homography(
    cam: &CameraModel,
    grid: &BevGrid,
    out: &OutputGrid,
    hi: usize,
    wi: usize,
) -> [f32; 9] {
    use super::geometry::{from_rows, rows};
    let (w, h) = (out.w as f64, out.h as f64);
    let n_out_inv = from_rows([
        [w / 2.0, 0.0, (w - 1.0) / 2.0],
        [0.0, h / 2.0, (h - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    let (sx, sy) = (wi as f64 / cam.width as f64, hi as f64 / cam.height as f64);
    let s_in = from_rows([
        [sx, 0.0, 0.5 * sx - 0.5],
        [0.0, sy, 0.5 * sy - 0.5],
        [0.0, 0.0, 1.0],
    ]);
    let (wi, hi) = (wi as f64, hi as f64);
    let n_in = from_rows([
        [2.0 / wi, 0.0, 1.0 / wi - 1.0],
        [0.0, 2.0 / hi, 1.0 / hi - 1.0],
        [0.0, 0.0, 1.0],
    ]);
    let m = n_in * s_in * cam.bev_to_image(grid) * out.to_native() * n_out_inv;
    // A positive scale leaves the mapping and the depth sign alone; keep entries near 1 for f32.
    let r = rows(&m);
    let scale = r.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut h9 = [0f32; 9];
    for k in 0..9 {
        h9[k] = (r[k / 3][k % 3] / scale) as f32;
    }
    h9
}

/// Per output cell, 1 when it is in the camera's half-space ([`in_half_space`] at the cell's
/// native BEV point).
pub fn half_space_mask(cam: &CameraModel, grid: &BevGrid, out: &OutputGrid) -> Vec<u8> {
    let mut mask = vec![0u8; out.h * out.w];
    for j in 0..out.h {
        for i in 0..out.w {
            let (u, v) = out.native_point(i, j);
            mask[j * out.w + i] = in_half_space(cam, grid, u, v) as u8;
        }
    }
    mask
}

/// Normalized position of output cell `i` of `n` (its centre), in f32 exactly as the GPU
/// warp (shaders/warp.wgsl, align_corners = false) computes it.
fn out_coord(i: usize, n: usize) -> f32 {
    (2.0 * i as f32 + 1.0) / n as f32 - 1.0
}

/// Nearest input index of a normalized coordinate, as the GPU warp computes it: unnormalize
/// ((x + 1)·n - 1)/2, round half to even, keep 0 ..= n-1.
fn nearest_index(x: f32, n: usize) -> Option<usize> {
    let k = (((x + 1.0) * n as f32 - 1.0) / 2.0).round_ties_even();
    (k >= 0.0 && k <= (n - 1) as f32).then_some(k as usize)
}

/// Per output cell, the input pixel it samples (or NO_SAMPLE): the f32 twin of the GPU
/// nearest warp (same operations in the same order) masked to the half-space.
fn sample_table(h: &[f32; 9], mask: &[u8], out: &OutputGrid, hi: usize, wi: usize) -> Vec<u32> {
    let mut table = vec![NO_SAMPLE; out.h * out.w];
    for row in 0..out.h {
        let gy = out_coord(row, out.h);
        for col in 0..out.w {
            let cell = row * out.w + col;
            if mask[cell] == 0 {
                continue;
            }
            let gx = out_coord(col, out.w);
            let pz = h[6] * gx + h[7] * gy + h[8];
            if !(pz > 0.0) {
                continue;
            }
            let u = (h[0] * gx + h[1] * gy + h[2]) / pz;
            let v = (h[3] * gx + h[4] * gy + h[5]) / pz;
            if let (Some(c), Some(r)) = (nearest_index(u, wi), nearest_index(v, hi)) {
                table[cell] = (r * wi + c) as u32;
            }
        }
    }
    table
}

/// What [`run_set`] did.
#[derive(Debug, Clone, Default)]
pub struct SetReport {
    pub written: Vec<PathBuf>,
    /// Problems: frames skipped (missing camera, unreadable image, wrong size) and
    /// unknown colours, each naming the file.
    pub problems: Vec<String>,
    pub failed_frames: usize,
}

/// Refuses an output folder that exists and holds files unless `force`; creates it.
pub fn prepare_out_dir(out: &Path, force: bool) -> Result<()> {
    if out.exists() {
        if !out.is_dir() {
            return Err(Error::data(out, "output path exists and is not a folder"));
        }
        let non_empty = std::fs::read_dir(out)
            .map_err(|e| Error::io(out, e))?
            .next()
            .is_some();
        if non_empty && !force {
            return Err(Error::data(
                out,
                "output folder exists and is not empty (pass --force to write into it)",
            ));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))
}

/// Runs the CPU baseline on every frame of a Cam2BEV-layout set and writes
/// `out/<frame>.png` in BEV palette colours. `size`: network grid (h, w), None = native.
/// A frame that cannot be read is reported and skipped; the others are still written.
/// `gpu`: run the GPU baseline (shared context; false = the CPU baseline; same output).
pub fn run_set(
    rig: &Rig,
    input: &Path,
    out: &Path,
    size: Option<(usize, usize)>,
    force: bool,
    sync_tolerance_ms: Option<f64>,
    gpu: bool,
) -> Result<SetReport> {
    let in_pal = Palette::input_default()?;
    let bev_pal = Palette::bev_default()?;
    let names = rig.camera_names();
    let set: FrameSet = discover(input, &names, sync_tolerance_ms)?;
    if same_dir(input, out) {
        return Err(Error::data(
            out,
            "output folder is (inside) the input set, which is never written; choose another --out",
        ));
    }
    prepare_out_dir(out, force)?;
    let gpu = if gpu {
        Some(crate::gpu::Context::shared()?)
    } else {
        None
    };
    let grid = BevGrid::from_drone(&rig.drone);
    let og = match size {
        Some((h, w)) => OutputGrid::network(&grid, h, w)?,
        None => OutputGrid::native(&grid),
    };
    let mut report = SetReport {
        problems: set.problems.clone(),
        ..Default::default()
    };
    let mut baselines: HashMap<Vec<(usize, usize)>, Backend> = HashMap::new();
    let mut classes: Vec<Vec<u8>> = vec![Vec::new(); names.len()];
    let mut bev = vec![0u8; og.h * og.w];
    let mut rgb = Vec::new();
    for frame in &set.frames {
        let mut sizes = Vec::with_capacity(names.len());
        let mut failed = false;
        for (k, path) in frame.camera_paths.iter().enumerate() {
            match read_rgb8(path) {
                Ok(img) => {
                    let unknown = in_pal.encode_classes(&img.data, &mut classes[k])?;
                    if unknown > 0 {
                        report.problems.push(format!(
                            "{}: {unknown} pixels of colours outside the input palette (not used)",
                            path.display()
                        ));
                    }
                    sizes.push((img.height, img.width));
                }
                Err(e) => {
                    report
                        .problems
                        .push(format!("frame `{}` skipped: {e}", frame.name));
                    failed = true;
                    break;
                }
            }
        }
        if failed {
            report.failed_frames += 1;
            continue;
        }
        if !baselines.contains_key(&sizes) {
            let b = IpmBaseline::new(rig, og.clone(), Some(&sizes), &in_pal, &bev_pal)?;
            let one_size = sizes.iter().all(|s| *s == sizes[0]);
            let backend = match &gpu {
                Some(ctx) if one_size => Backend::Gpu(Box::new(
                    super::ipm_gpu::GpuIpmBaseline::new(ctx.clone(), b)?,
                )),
                _ => Backend::Cpu(b), // the GPU batch needs one size for all cameras
            };
            baselines.insert(sizes.clone(), backend);
        }
        let refs: Vec<&[u8]> = classes.iter().map(Vec::as_slice).collect();
        match baselines.get_mut(&sizes) {
            Some(Backend::Cpu(b)) => b.run(&refs, &mut bev)?,
            Some(Backend::Gpu(b)) => b.run(&refs, &mut bev)?,
            None => unreachable!("inserted above"),
        }
        bev_pal.decode(&bev, &mut rgb);
        let path = out.join(format!("{}.png", frame.name));
        write_png_rgb8(&path, og.w, og.h, &rgb)?;
        report.written.push(path);
    }
    Ok(report)
}

enum Backend {
    Cpu(IpmBaseline),
    Gpu(Box<super::ipm_gpu::GpuIpmBaseline>),
}

/// Whether `out` is the input folder or inside it (the input folder is never written).
fn same_dir(input: &Path, out: &Path) -> bool {
    let Ok(inp) = input.canonicalize() else {
        return false;
    };
    // `out` may not exist yet: resolve its nearest existing ancestor.
    let mut existing = out.to_path_buf();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (
            existing.file_name().map(|n| n.to_os_string()),
            existing.parent(),
        ) {
            (Some(name), Some(parent)) => {
                rest.push(name);
                existing = if parent.as_os_str().is_empty() {
                    PathBuf::from(".")
                } else {
                    parent.to_path_buf()
                };
            }
            _ => return false,
        }
    }
    let Ok(mut resolved) = existing.canonicalize() else {
        return false;
    };
    for name in rest.into_iter().rev() {
        resolved.push(name);
    }
    resolved.starts_with(&inp)
}
