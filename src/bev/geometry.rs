//! Camera and BEV-grid geometry of the Cam2BEV family (formulas: shared notes
//! cam2bev_conventions.md, restated in docs/geometry.md).
//!
//! Frames: vehicle x forward, y left, z up, origin on the ground; camera (OpenCV) x right,
//! y down, z along the optical axis. Pixel coordinates are (u = column, v = row) and integer
//! values are pixel centres (OpenCV convention). Matrices are built in f64 with glam;
//! glam is column-major, so every row-major export goes through [`rows`].

use glam::{DMat3, DVec2, DVec3, DVec4};

use super::rig::CameraParams;
use crate::{Error, Result};

/// Fixed axis swap vehicle -> camera (x forward -> z, y left -> -x, z up -> -y).
pub fn axis_swap() -> DMat3 {
    from_rows([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
}

/// Builds a glam matrix from row-major rows.
pub fn from_rows(r: [[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(&r).transpose()
}

/// Row-major rows of a glam matrix (the JSON / ONNX layout `[[r0],[r1],[r2]]`).
pub fn rows(m: &DMat3) -> [[f64; 3]; 3] {
    m.transpose().to_cols_array_2d()
}

fn rot_x(a: f64) -> DMat3 {
    let (s, c) = a.sin_cos();
    from_rows([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
}
fn rot_y(a: f64) -> DMat3 {
    let (s, c) = a.sin_cos();
    from_rows([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
}
fn rot_z(a: f64) -> DMat3 {
    let (s, c) = a.sin_cos();
    from_rows([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
}

/// One pinhole camera: `x_img ~ K (R X + t)` for a vehicle-frame point X.
#[derive(Debug, Clone)]
pub struct CameraModel {
    pub name: String,
    pub k: DMat3,
    /// Rotation vehicle -> camera.
    pub r: DMat3,
    /// Translation vehicle -> camera (t = -R C).
    pub t: DVec3,
    pub width: usize,
    pub height: usize,
    pub yaw_rad: f64,
}

impl CameraModel {
    /// K, R = Rs·Rz(-yaw)·Ry(-pitch)·Rx(-roll), t = -R·C; image size 2·px x 2·py.
    pub fn new(p: &CameraParams) -> CameraModel {
        let k = from_rows([[p.fx, 0.0, p.px], [0.0, p.fy, p.py], [0.0, 0.0, 1.0]]);
        let (yaw, pitch, roll) = (
            p.yaw.to_radians(),
            p.pitch.to_radians(),
            p.roll.to_radians(),
        );
        let r = axis_swap() * rot_z(-yaw) * rot_y(-pitch) * rot_x(-roll);
        let c = DVec3::new(p.x_cam, p.y_cam, p.z_cam);
        let t = -(r * c);
        CameraModel {
            name: p.name.clone(),
            k,
            r,
            t,
            width: (2.0 * p.px).round().max(0.0) as usize,
            height: (2.0 * p.py).round().max(0.0) as usize,
            yaw_rad: yaw,
        }
    }

    /// P = K [R | t], row-major 3x4.
    pub fn projection(&self) -> [[f64; 4]; 3] {
        let kr = rows(&(self.k * self.r));
        let kt = self.k * self.t;
        let kt = [kt.x, kt.y, kt.z];
        let mut p = [[0.0; 4]; 3];
        for i in 0..3 {
            p[i] = [kr[i][0], kr[i][1], kr[i][2], kt[i]];
        }
        p
    }

    /// Camera origin in the vehicle frame (C = -Rᵀ t).
    pub fn center(&self) -> DVec3 {
        -(self.r.transpose() * self.t)
    }

    /// Homogeneous image point of a vehicle point: P · (X, 1). Its third component is the
    /// depth along the optical axis (non-positive behind the camera).
    pub fn project_homogeneous(&self, p: DVec3) -> DVec3 {
        self.k * (self.r * p + self.t)
    }

    /// Vehicle point -> pixel (u = column, v = row); None when on or behind the image plane
    /// through the camera centre.
    pub fn project(&self, p: DVec3) -> Option<DVec2> {
        let h = self.project_homogeneous(p);
        (h.z > 0.0).then(|| DVec2::new(h.x / h.z, h.y / h.z))
    }

    /// Unit direction (vehicle frame) of the ray through pixel (u, v).
    pub fn pixel_ray(&self, u: f64, v: f64) -> DVec3 {
        let d = self.k.inverse() * DVec3::new(u, v, 1.0);
        (self.r.transpose() * d).normalize()
    }

    /// H_img_from_bev = P · M: BEV pixel (u, v, 1) -> homogeneous camera pixel.
    pub fn bev_to_image(&self, grid: &BevGrid) -> DMat3 {
        let p = self.projection();
        let m = grid.ground_matrix();
        let mut out = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                out[i][j] = (0..4).map(|k| p[i][k] * m[k][j]).sum();
            }
        }
        from_rows(out)
    }
}

/// The BEV output grid defined by the drone camera: `height` rows x `width` columns,
/// vehicle +x to the right along columns, +y up along rows, ego at `shift`.
#[derive(Debug, Clone, PartialEq)]
pub struct BevGrid {
    pub height: usize,
    pub width: usize,
    /// Metres covered along the columns (vehicle x).
    pub extent_x: f64,
    /// Metres covered along the rows (vehicle y).
    pub extent_y: f64,
    pub px_per_m_row: f64,
    pub px_per_m_col: f64,
    /// Pixel row of the vehicle origin.
    pub shift_row: f64,
    /// Pixel column of the vehicle origin.
    pub shift_col: f64,
}

impl BevGrid {
    pub fn from_drone(d: &CameraParams) -> BevGrid {
        let hf = 2.0 * d.py;
        let wf = 2.0 * d.px;
        let extent_x = wf / d.fx * d.z_cam;
        let extent_y = hf / d.fy * d.z_cam;
        let px_per_m_row = hf / extent_y;
        let px_per_m_col = wf / extent_x;
        BevGrid {
            height: hf.round().max(0.0) as usize,
            width: wf.round().max(0.0) as usize,
            extent_x,
            extent_y,
            px_per_m_row,
            px_per_m_col,
            shift_row: hf / 2.0 + d.y_cam * px_per_m_row,
            shift_col: wf / 2.0 - d.x_cam * px_per_m_col,
        }
    }

    /// M (4x3, row-major): BEV pixel (u, v, 1) -> ground point (x, y, 0, 1).
    pub fn ground_matrix(&self) -> [[f64; 3]; 4] {
        [
            [
                1.0 / self.px_per_m_col,
                0.0,
                -self.shift_col / self.px_per_m_col,
            ],
            [
                0.0,
                -1.0 / self.px_per_m_row,
                self.shift_row / self.px_per_m_row,
            ],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
        ]
    }

    /// BEV pixel (column u, row v) -> vehicle ground point (x, y) in metres.
    pub fn pixel_to_ground(&self, u: f64, v: f64) -> DVec2 {
        DVec2::new(
            (u - self.shift_col) / self.px_per_m_col,
            (self.shift_row - v) / self.px_per_m_row,
        )
    }

    /// Vehicle ground point (x, y) -> BEV pixel (column u, row v).
    pub fn ground_to_pixel(&self, x: f64, y: f64) -> DVec2 {
        DVec2::new(
            self.shift_col + x * self.px_per_m_col,
            self.shift_row - y * self.px_per_m_row,
        )
    }

    /// The ground point (x, y, 0) of a BEV pixel as a 3-vector.
    pub fn pixel_to_ground3(&self, u: f64, v: f64) -> DVec3 {
        let g = self.pixel_to_ground(u, v);
        DVec3::new(g.x, g.y, 0.0)
    }
}

/// A 3x3 homography whose determinant is negligible against its scale cannot be inverted.
fn is_singular(m: &DMat3) -> bool {
    let scale = m.to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let det = m.determinant();
    !(scale > 0.0) || !det.is_finite() || det.abs() <= 1e-12 * scale * scale * scale
}

/// IPM: native camera pixel (u, v, 1) -> homogeneous native BEV pixel, the inverse of
/// P · M. Error (naming the camera) when the ground homography is singular.
pub fn image_to_bev(cam: &CameraModel, grid: &BevGrid) -> Result<DMat3> {
    let h = cam.bev_to_image(grid);
    if is_singular(&h) {
        return Err(Error::invalid(
            format!("camera `{}`", cam.name),
            "its ground homography P·M is singular (camera centre on the ground plane?)",
        ));
    }
    Ok(h.inverse())
}

fn check_network_size(what: &str, h: usize, w: usize) -> Result<()> {
    if h == 0 || w == 0 || h > w {
        return Err(Error::invalid(
            what,
            format!("network size {h}x{w} (HxW) must be non-zero with h/w <= 1 (1:2 is the usual aspect)"),
        ));
    }
    Ok(())
}

/// H_norm: normalized BEV coordinates of the network grid (x, y in [-1, 1] across the
/// cropped and resized BEV of size h x w) -> normalized coordinates of the network camera
/// image (the camera centre-cropped to aspect h/w and resized to h x w). Built exactly as
/// the notes: H_norm = inverse(So · Ko · To · IPM · Ki · Ti · Si). Depends only on h/w.
pub fn bev_to_camera_normalized(
    cam: &CameraModel,
    grid: &BevGrid,
    h: usize,
    w: usize,
) -> Result<DMat3> {
    check_network_size(&format!("camera `{}`", cam.name), h, w)?;
    let (hf, wf) = (h as f64, w as f64);
    let (hc, wc) = (cam.height as f64, cam.width as f64);
    let (hb_full, wb) = (grid.height as f64, grid.width as f64);
    let ipm = image_to_bev(cam, grid)?;
    let s = wf / wc;
    let hs = s * hc;
    let oy = (hs - hf) / 2.0;
    let ti = from_rows([[1.0, 0.0, 0.0], [0.0, 1.0, oy], [0.0, 0.0, 1.0]]);
    let ki = from_rows([[wc / wf, 0.0, 0.0], [0.0, hc / hs, 0.0], [0.0, 0.0, 1.0]]);
    let hb = hf / wf * wb;
    let to = from_rows([
        [1.0, 0.0, 0.0],
        [0.0, 1.0, -(hb_full - hb) / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    let ko = from_rows([[wf / wb, 0.0, 0.0], [0.0, hf / hb, 0.0], [0.0, 0.0, 1.0]]);
    let cv_hr = ko * to * ipm * ki * ti;
    let si = from_rows([
        [wf / 2.0, 0.0, wf / 2.0],
        [0.0, hf / 2.0, hf / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    let so = si.inverse();
    let fwd = so * cv_hr * si;
    if is_singular(&fwd) {
        return Err(Error::invalid(
            format!("camera `{}`", cam.name),
            "normalized homography is singular",
        ));
    }
    Ok(fwd.inverse())
}

/// Baseline visibility: the BEV cell's azimuth, seen from the vehicle origin, differs from
/// the camera yaw by less than 90 degrees (strict). Computed as an angle difference, not a
/// dot product, so that cells on the axes through the origin are decided exactly.
pub fn in_half_space(cam: &CameraModel, grid: &BevGrid, u: f64, v: f64) -> bool {
    let g = grid.pixel_to_ground(u, v);
    if g.x == 0.0 && g.y == 0.0 {
        return false; // the origin has no azimuth
    }
    let az = g.y.atan2(g.x);
    let mut d = (az - cam.yaw_rad) % std::f64::consts::TAU;
    if d > std::f64::consts::PI {
        d -= std::f64::consts::TAU;
    } else if d < -std::f64::consts::PI {
        d += std::f64::consts::TAU;
    }
    d.abs() < std::f64::consts::FRAC_PI_2
}

/// Applies a homography to (x, y, 1), returning the homogeneous result.
pub fn apply(h: &DMat3, x: f64, y: f64) -> DVec3 {
    *h * DVec3::new(x, y, 1.0)
}

/// Projects a homogeneous 4-vector with a row-major 3x4 matrix.
pub fn apply_3x4(p: &[[f64; 4]; 3], x: DVec4) -> DVec3 {
    let r = |i: usize| p[i][0] * x.x + p[i][1] * x.y + p[i][2] * x.z + p[i][3] * x.w;
    DVec3::new(r(0), r(1), r(2))
}

/// The network-grid crop and resize (notes: "centre-cropped to 1:2, then resized"):
/// a native image of `src_h x src_w` is centre-cropped to the aspect `h/w` (rows removed
/// when it is taller, columns when it is wider; integer offset = floor(excess / 2)) and
/// resized to `h x w` by nearest neighbour sampling at output pixel centres:
/// `src = offset + floor((i + 0.5) · crop / out)` (PIL NEAREST / OpenCV INTER_NEAREST_EXACT).
/// For 604x964 -> 256x512: crop 482 rows from row 61.
#[derive(Debug, Clone, PartialEq)]
pub struct CropResize {
    pub src_h: usize,
    pub src_w: usize,
    pub h: usize,
    pub w: usize,
    /// First source row / column of the crop.
    pub row0: usize,
    pub col0: usize,
    /// Crop size in source pixels.
    pub crop_h: usize,
    pub crop_w: usize,
    /// Source row for each output row, source column for each output column.
    pub src_rows: Vec<usize>,
    pub src_cols: Vec<usize>,
}

impl CropResize {
    pub fn new(src_h: usize, src_w: usize, h: usize, w: usize) -> Result<CropResize> {
        if src_h == 0 || src_w == 0 || h == 0 || w == 0 {
            return Err(Error::invalid(
                "crop/resize",
                format!("sizes must be non-zero: {src_h}x{src_w} -> {h}x{w}"),
            ));
        }
        // Compare src_h/src_w with h/w in integers to avoid rounding doubt.
        let (crop_h, crop_w) = if src_h * w >= h * src_w {
            (((src_w * h) as f64 / w as f64).round() as usize, src_w)
        } else {
            (src_h, ((src_h * w) as f64 / h as f64).round() as usize)
        };
        let (crop_h, crop_w) = (crop_h.clamp(1, src_h), crop_w.clamp(1, src_w));
        let row0 = (src_h - crop_h) / 2;
        let col0 = (src_w - crop_w) / 2;
        let map = |n_out: usize, n_crop: usize, off: usize| -> Vec<usize> {
            (0..n_out)
                .map(|i| off + (((2 * i + 1) * n_crop) / (2 * n_out)).min(n_crop - 1))
                .collect()
        };
        Ok(CropResize {
            src_h,
            src_w,
            h,
            w,
            row0,
            col0,
            crop_h,
            crop_w,
            src_rows: map(h, crop_h, row0),
            src_cols: map(w, crop_w, col0),
        })
    }

    /// Resizes a row-major image of `src_h x src_w` pixels of any copyable type
    /// (u8 class index, [u8; 3] colour, ...) into `out` (length h·w, reused).
    pub fn apply_into<T: Copy>(&self, src: &[T], out: &mut Vec<T>) -> Result<()> {
        if src.len() != self.src_h * self.src_w {
            return Err(Error::shape(
                "crop/resize",
                "image",
                format!(
                    "{}x{} = {} pixels",
                    self.src_h,
                    self.src_w,
                    self.src_h * self.src_w
                ),
                format!("{} pixels", src.len()),
            ));
        }
        out.clear();
        out.reserve(self.h * self.w);
        for &r in &self.src_rows {
            let row = &src[r * self.src_w..(r + 1) * self.src_w];
            out.extend(self.src_cols.iter().map(|&c| row[c]));
        }
        Ok(())
    }

    pub fn apply<T: Copy>(&self, src: &[T]) -> Result<Vec<T>> {
        let mut out = Vec::with_capacity(self.h * self.w);
        self.apply_into(src, &mut out)?;
        Ok(out)
    }

    /// Resizes an interleaved image with `channels` values per pixel (e.g. RGB8 bytes).
    pub fn apply_interleaved<T: Copy>(
        &self,
        src: &[T],
        channels: usize,
        out: &mut Vec<T>,
    ) -> Result<()> {
        if src.len() != self.src_h * self.src_w * channels {
            return Err(Error::shape(
                "crop/resize",
                "image",
                format!("{}x{}x{} values", self.src_h, self.src_w, channels),
                format!("{} values", src.len()),
            ));
        }
        out.clear();
        out.reserve(self.h * self.w * channels);
        for &r in &self.src_rows {
            for &c in &self.src_cols {
                let i = (r * self.src_w + c) * channels;
                out.extend_from_slice(&src[i..i + channels]);
            }
        }
        Ok(())
    }
}

/// Crop + nearest resize of a native image to the network size (see [`CropResize`]).
pub fn crop_resize_nearest<T: Copy>(
    src: &[T],
    src_h: usize,
    src_w: usize,
    h: usize,
    w: usize,
) -> Result<Vec<T>> {
    CropResize::new(src_h, src_w, h, w)?.apply(src)
}

/// Everything the baseline and the network need from a rig at one network size:
/// per camera (rig order) the model, the native IPM and H_norm at `h x w`.
#[derive(Debug, Clone)]
pub struct RigGeometry {
    pub grid: BevGrid,
    pub cameras: Vec<CameraModel>,
    /// Native camera pixel -> native BEV pixel, per camera.
    pub image_to_bev: Vec<DMat3>,
    /// Normalized network BEV -> normalized network camera, per camera, at `size`.
    pub bev_to_camera_normalized: Vec<DMat3>,
    /// Network size (h, w).
    pub size: (usize, usize),
}

impl RigGeometry {
    /// `size` = network (h, w); None = the drone's native BEV size.
    pub fn new(rig: &super::rig::Rig, size: Option<(usize, usize)>) -> Result<RigGeometry> {
        let grid = BevGrid::from_drone(&rig.drone);
        let (h, w) = size.unwrap_or((grid.height, grid.width));
        let cameras: Vec<CameraModel> = rig.cameras.iter().map(CameraModel::new).collect();
        let mut ipm = Vec::new();
        let mut hn = Vec::new();
        for cam in &cameras {
            ipm.push(image_to_bev(cam, &grid)?);
            hn.push(bev_to_camera_normalized(cam, &grid, h, w)?);
        }
        Ok(RigGeometry {
            grid,
            cameras,
            image_to_bev: ipm,
            bev_to_camera_normalized: hn,
            size: (h, w),
        })
    }

    /// The `--print-homographies` object:
    /// `{"cameras": {"front": {"image_to_bev": [[..],[..],[..]], "bev_to_camera_normalized": [..]}, ...}}`
    /// (cameras in rig order, matrices row-major).
    pub fn homographies_json(&self) -> String {
        let mat = |m: &DMat3| -> String {
            let r = rows(m);
            let row = |i: usize| {
                let v: Vec<String> = r[i].iter().map(|x| json_number(*x)).collect();
                format!("[{}]", v.join(", "))
            };
            format!("[{}, {}, {}]", row(0), row(1), row(2))
        };
        let entries: Vec<String> = self
            .cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                format!(
                    "{}: {{\"image_to_bev\": {}, \"bev_to_camera_normalized\": {}}}",
                    serde_json::Value::String(c.name.clone()),
                    mat(&self.image_to_bev[i]),
                    mat(&self.bev_to_camera_normalized[i])
                )
            })
            .collect();
        format!("{{\"cameras\": {{{}}}}}", entries.join(", "))
    }
}

/// Shortest round-tripping decimal form of a finite f64 (the matrices are always finite);
/// -0 prints as 0.
fn json_number(x: f64) -> String {
    let x = if x == 0.0 { 0.0 } else { x };
    serde_json::Number::from_f64(x)
        .map(|n| n.to_string())
        .unwrap_or_else(|| "null".into())
}

/// Parses a network size written `HxW` (e.g. `256x512`).
pub fn parse_size(s: &str) -> Result<(usize, usize)> {
    let bad = || Error::invalid("--size", format!("expected HxW such as 256x512, got `{s}`"));
    let (a, b) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let h: usize = a.trim().parse().map_err(|_| bad())?;
    let w: usize = b.trim().parse().map_err(|_| bad())?;
    check_network_size("--size", h, w)?;
    Ok((h, w))
}
