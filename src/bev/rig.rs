//! Camera rigs in the Cam2BEV layout: a folder of flat YAML files, one per camera
//! (`front.yaml`, `rear.yaml`, `left.yaml`, `right.yaml`, any further `*.yaml`), plus
//! `drone.yaml`, the virtual top-down camera that fixes the BEV grid.
//!
//! The files are flat `key: value` maps, so they are parsed here directly (no YAML crate):
//! every error names the file and the key.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The ten Cam2BEV keys every camera file must hold.
pub const KEYS: [&str; 10] = [
    "fx", "fy", "px", "py", "yaw", "pitch", "roll", "XCam", "YCam", "ZCam",
];

/// The standard vehicle cameras, in the rig's fixed order (also the baseline's paste order).
pub const STANDARD_CAMERAS: [&str; 4] = ["front", "rear", "left", "right"];

/// One camera file as written: intrinsics in pixels, angles in degrees, position in metres
/// (vehicle frame: x forward, y left, z up, origin on the ground).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraParams {
    pub name: String,
    pub fx: f64,
    pub fy: f64,
    pub px: f64,
    pub py: f64,
    pub yaw: f64,
    pub pitch: f64,
    pub roll: f64,
    pub x_cam: f64,
    pub y_cam: f64,
    pub z_cam: f64,
}

/// A loaded rig: vehicle cameras in rig order (front, rear, left, right, then the other
/// files sorted by name) and the drone camera that defines the BEV grid.
#[derive(Debug, Clone)]
pub struct Rig {
    pub dir: PathBuf,
    pub cameras: Vec<CameraParams>,
    pub drone: CameraParams,
}

impl Rig {
    /// Loads and validates every camera file of `dir`. The four standard cameras and
    /// `drone.yaml` must exist; a degenerate camera (its ground homography is singular)
    /// is an error naming the file and the key at fault.
    pub fn load(dir: &Path) -> Result<Rig> {
        if !dir.is_dir() {
            return Err(Error::Config {
                file: dir.to_path_buf(),
                key: "(rig folder)".into(),
                msg: "not a folder; a rig is a folder of per-camera YAML files".into(),
            });
        }
        let drone = CameraParams::load(&dir.join("drone.yaml"), "drone")?;
        let mut cameras = Vec::new();
        for name in STANDARD_CAMERAS {
            cameras.push(CameraParams::load(&dir.join(format!("{name}.yaml")), name)?);
        }
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut extra = Vec::new();
        for entry in entries {
            let path = entry.map_err(|e| Error::io(dir, e))?.path();
            let is_yaml = path.extension().is_some_and(|e| e == "yaml" || e == "yml");
            let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else {
                continue;
            };
            if is_yaml && path.is_file() && stem != "drone" && !STANDARD_CAMERAS.contains(&stem) {
                extra.push((stem.to_string(), path.clone()));
            }
        }
        extra.sort();
        for (name, path) in &extra {
            if cameras.iter().any(|c| &c.name == name) {
                return Err(Error::Config {
                    file: path.clone(),
                    key: "(file name)".into(),
                    msg: format!("camera `{name}` is defined twice (.yaml and .yml)"),
                });
            }
            cameras.push(CameraParams::load(path, name)?);
        }
        Rig::from_params(dir, cameras, drone)
    }

    /// A rig from parsed camera files (`dir` names them in errors), with every check of
    /// [`Rig::load`]: the drone's intrinsics and height, each camera's intrinsics and ground
    /// homography.
    pub fn from_params(dir: &Path, cameras: Vec<CameraParams>, drone: CameraParams) -> Result<Rig> {
        check_positive(&dir.join("drone.yaml"), &drone)?;
        if !(drone.z_cam > 0.0) {
            return Err(Error::Config {
                file: dir.join("drone.yaml"),
                key: "ZCam".into(),
                msg: format!(
                    "the drone height must be > 0 (it sets the BEV extent), got {}",
                    drone.z_cam
                ),
            });
        }
        check_grid(&dir.join("drone.yaml"), &drone)?;
        let rig = Rig {
            dir: dir.to_path_buf(),
            cameras,
            drone,
        };
        rig.validate()?;
        Ok(rig)
    }

    /// The rig shipped with the crate (Cam2BEV 1_FRLR).
    pub fn default_dir() -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/rigs/cam2bev_1_FRLR"))
    }

    /// The shipped rig, loaded.
    pub fn load_default() -> Result<Rig> {
        Rig::load(&Rig::default_dir())
    }

    pub fn camera(&self, name: &str) -> Option<&CameraParams> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// Camera names in rig order.
    pub fn camera_names(&self) -> Vec<&str> {
        self.cameras.iter().map(|c| c.name.as_str()).collect()
    }

    /// The file a camera of this rig was read from.
    pub fn camera_file(&self, name: &str) -> PathBuf {
        let yaml = self.dir.join(format!("{name}.yaml"));
        if yaml.exists() {
            yaml
        } else {
            self.dir.join(format!("{name}.yml"))
        }
    }

    /// Checks every vehicle camera against the BEV grid: positive intrinsics and a
    /// non-singular ground homography (the camera centre must not lie on the ground).
    fn validate(&self) -> Result<()> {
        let grid = super::geometry::BevGrid::from_drone(&self.drone);
        for cam in &self.cameras {
            let file = self.camera_file(&cam.name);
            check_positive(&file, cam)?;
            let model = super::geometry::CameraModel::new(cam);
            if super::geometry::image_to_bev(&model, &grid).is_err() {
                return Err(Error::Config {
                    file,
                    key: "ZCam".into(),
                    msg: format!(
                        "camera `{}` gives a singular ground homography (its centre lies on the \
                         ground plane, ZCam = {}); a camera must be above or below the ground",
                        cam.name, cam.z_cam
                    ),
                });
            }
        }
        Ok(())
    }
}

/// Positive intrinsics, and a principal point that keeps the image (2 px x 2 py, also the
/// drone's BEV grid) within the image size limit: the grid and the camera buffers are
/// allocated from these numbers.
fn check_positive(file: &Path, p: &CameraParams) -> Result<()> {
    let max_half = f64::from(super::imageio::MAX_IMAGE_SIDE / 2);
    let err = |key: &str, msg: String| Error::Config {
        file: file.to_path_buf(),
        key: key.into(),
        msg,
    };
    // A camera farther than any BEV extent makes the homography lose all precision (and the
    // singular check would then blame ZCam). With these bounds every homography is finite.
    for (key, v) in [("XCam", p.x_cam), ("YCam", p.y_cam), ("ZCam", p.z_cam)] {
        if v.abs() > MAX_BEV_EXTENT_M {
            return Err(err(
                key,
                format!("{v} m is out of range (at most {MAX_BEV_EXTENT_M} m from the origin)"),
            ));
        }
    }
    for (key, v) in [("fx", p.fx), ("fy", p.fy), ("px", p.px), ("py", p.py)] {
        if !(v > 0.0) {
            return Err(err(key, format!("must be > 0 (pixels), got {v}")));
        }
        // Pixel values beyond any real sensor only lose the homography's precision.
        if v > MAX_PIXELS {
            return Err(err(
                key,
                format!("{v} pixels is out of range (at most {MAX_PIXELS})"),
            ));
        }
        if matches!(key, "px" | "py") && v > max_half {
            return Err(err(
                key,
                format!(
                    "{v} gives an image over {} pixels on a side (the principal point is the image centre)",
                    super::imageio::MAX_IMAGE_SIDE
                ),
            ));
        }
    }
    // The image is 2·px x 2·py pixels (the principal point at its centre): a positive px that
    // rounds to an empty image would only fail later, far from the file that caused it.
    for (key, v, side) in [("px", p.px, "wide"), ("py", p.py, "high")] {
        if (2.0 * v).round() < 1.0 {
            return Err(err(
                key,
                format!("{key} = {v} gives an image 0 pixels {side} (the image is 2·px x 2·py)"),
            ));
        }
    }
    // A positive but subnormal focal length passes the test above and divides to infinity.
    for (key, v) in [("fx", p.fx), ("fy", p.fy)] {
        if !(1.0 / v).is_finite() {
            return Err(err(
                key,
                format!("{v} is too small (1/{key} is not a finite number)"),
            ));
        }
    }
    Ok(())
}

/// The BEV extent in metres is 2·px / fx · ZCam (and 2·py / fy · ZCam): finite, positive
/// values can still overflow it, or make it so large that every camera's ground homography
/// overflows later (and the error would then name a camera file instead of this one).
const MAX_BEV_EXTENT_M: f64 = 1e6;

/// The largest focal length or principal point accepted, in pixels.
const MAX_PIXELS: f64 = 1e7;

fn check_grid(file: &Path, d: &CameraParams) -> Result<()> {
    let g = super::geometry::BevGrid::from_drone(d);
    let ok = |extent: f64, scale: f64| {
        extent.is_finite()
            && extent > 0.0
            && extent <= MAX_BEV_EXTENT_M
            && scale.is_finite()
            && scale > 0.0
    };
    for (key, extent, scale) in [
        ("fx", g.extent_x, g.px_per_m_col),
        ("fy", g.extent_y, g.px_per_m_row),
    ] {
        if !ok(extent, scale) {
            return Err(Error::Config {
                file: file.to_path_buf(),
                key: key.into(),
                msg: format!(
                    "{key} = {} with ZCam = {} gives a BEV extent of {extent} m, {scale} pixels \
                     per metre (the extent must be > 0 and at most {MAX_BEV_EXTENT_M} m)",
                    if key == "fx" { d.fx } else { d.fy },
                    d.z_cam
                ),
            });
        }
    }
    Ok(())
}

impl CameraParams {
    /// Reads one flat YAML camera file.
    pub fn load(path: &Path, name: &str) -> Result<CameraParams> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        CameraParams::parse(&text, path, name)
    }

    /// Parses `key: value` lines (comments with `#`, blank lines ignored). `file` is only
    /// used to name errors.
    pub fn parse(text: &str, file: &Path, name: &str) -> Result<CameraParams> {
        let cfg = |key: &str, msg: String| Error::Config {
            file: file.to_path_buf(),
            key: key.into(),
            msg,
        };
        let mut values: [Option<f64>; 10] = [None; 10];
        for (lineno, raw) in text.lines().enumerate() {
            let line = strip_comment(raw).trim();
            if line.is_empty() || line == "---" || line == "..." {
                continue;
            }
            let Some((key, value)) = line.split_once(':') else {
                return Err(cfg(
                    &format!("line {}", lineno + 1),
                    format!("expected `key: value`, got `{}`", raw.trim()),
                ));
            };
            let key = unquote(key.trim());
            let value = unquote(value.trim());
            let Some(slot) = KEYS.iter().position(|k| *k == key) else {
                continue; // unknown keys are tolerated, as in the Cam2BEV tools
            };
            if values[slot].is_some() {
                return Err(cfg(key, "appears twice".into()));
            }
            values[slot] = Some(parse_number(value).map_err(|msg| cfg(key, msg))?);
        }
        let mut out = [0.0f64; 10];
        for (i, key) in KEYS.iter().enumerate() {
            out[i] = values[i].ok_or_else(|| cfg(key, "missing".into()))?;
        }
        let [fx, fy, px, py, yaw, pitch, roll, x_cam, y_cam, z_cam] = out;
        Ok(CameraParams {
            name: name.to_string(),
            fx,
            fy,
            px,
            py,
            yaw,
            pitch,
            roll,
            x_cam,
            y_cam,
            z_cam,
        })
    }
}

fn strip_comment(line: &str) -> &str {
    // A `#` starts a comment at line start or after whitespace (YAML rule).
    let bytes = line.as_bytes();
    for (i, &b) in bytes.iter().enumerate() {
        if b == b'#' && (i == 0 || bytes[i - 1].is_ascii_whitespace()) {
            return &line[..i];
        }
    }
    line
}

fn unquote(s: &str) -> &str {
    let b = s.as_bytes();
    if b.len() >= 2
        && ((b[0] == b'"' && b[b.len() - 1] == b'"') || (b[0] == b'\'' && b[b.len() - 1] == b'\''))
    {
        &s[1..s.len() - 1]
    } else {
        s
    }
}

fn parse_number(value: &str) -> std::result::Result<f64, String> {
    if value.is_empty() {
        return Err("has no value (expected a number)".into());
    }
    let lower = value.to_ascii_lowercase();
    let yaml_special = matches!(
        lower.trim_start_matches(['+', '-']),
        ".inf" | ".nan" | "inf" | "nan" | "infinity"
    );
    if yaml_special {
        return Err(format!("must be a finite number, got `{value}`"));
    }
    match value.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("must be a finite number, got `{value}`")),
        Err(_) => Err(format!("expected a number, got `{value}`")),
    }
}
