//! Rig folders from CARLA camera definitions (`examples/rig --from-carla FILE.json --out DIR`).
//!
//! Input: a JSON object with one entry per camera (`front`, `rear`, `left`, `right`, `drone`),
//! each `{"x", "y", "z", "roll", "pitch", "yaw", "fov", "image_size_x", "image_size_y"}` as a
//! CARLA sensor is attached to the ego vehicle: metres in CARLA's left-handed vehicle frame
//! (x forward, y right, z up), degrees in Unreal's `FRotator` conventions (positive yaw turns
//! right, positive pitch looks up, positive roll lowers the right side), horizontal field of
//! view in degrees, image size in pixels. Output: the rig YAML files of rigs/ (vehicle frame x
//! forward, y left, z up; the angle product of the Cam2BEV notes). The conversion, with a worked
//! example, is in docs/geometry.md ("CARLA rigs"):
//!
//! - intrinsics: square pixels, f = W / (2 tan(fov / 2)), principal point at the image centre
//!   (px = W/2, py = H/2): what CARLA's pinhole camera renders;
//! - position: (XCam, YCam, ZCam) = (x, -y, z) (mirror y: left-handed -> right-handed);
//! - rotation: the camera's axes from Unreal's rotation matrix (rows forward, right, up in the
//!   vehicle frame), mirrored in y, give the camera -> vehicle rotation A with the OpenCV camera
//!   axes (x = right, y = -up, z = forward) as columns; the rig writes A = Rx(roll) Ry(pitch)
//!   Rz(yaw) Rs^T, so yaw / pitch / roll are read off B = A Rs. The two conventions apply their
//!   angles in different orders (Unreal: roll, then pitch, then yaw; the rig: yaw, then pitch,
//!   then roll, about the fixed vehicle axes), so only a pure yaw maps to a plain sign flip;
//!   in general the angles are re-derived from the matrix.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::geometry::{axis_swap, rows};
use super::rig::{CameraParams, Rig};
use crate::{Error, Result};

/// The entries a CARLA rig file must have: the four vehicle cameras and the top-down drone.
pub const CARLA_CAMERAS: [&str; 5] = ["front", "rear", "left", "right", "drone"];

/// The keys of one CARLA camera entry.
pub const CARLA_KEYS: [&str; 9] = [
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
    "fov",
    "image_size_x",
    "image_size_y",
];

/// One CARLA camera as given (CARLA's frame and conventions, see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct CarlaCamera {
    pub name: String,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    /// Horizontal field of view, degrees.
    pub fov: f64,
    pub image_size_x: u32,
    pub image_size_y: u32,
}

/// Unreal's rotation matrix of an `FRotator` (degrees): rows are the rotated forward, right
/// and up axes in the parent (vehicle) frame, CARLA's left-handed coordinates.
pub fn unreal_axes(roll: f64, pitch: f64, yaw: f64) -> [DVec3; 3] {
    let (sp, cp) = pitch.to_radians().sin_cos();
    let (sy, cy) = yaw.to_radians().sin_cos();
    let (sr, cr) = roll.to_radians().sin_cos();
    [
        DVec3::new(cp * cy, cp * sy, sp),
        DVec3::new(sr * sp * cy - cr * sy, sr * sp * sy + cr * cy, -sr * cp),
        DVec3::new(-(cr * sp * cy + sr * sy), cy * sr - cr * sp * sy, cr * cp),
    ]
}

/// Rig angles (yaw, pitch, roll in degrees) with `Rx(roll) Ry(pitch) Rz(yaw) = b`. At
/// pitch = +-90 degrees only yaw + roll (or yaw - roll) is defined; yaw is then 0.
fn rig_angles(b: &DMat3) -> (f64, f64, f64) {
    let m = rows(b);
    let pitch = m[0][2].clamp(-1.0, 1.0).asin();
    let (yaw, roll) = if pitch.cos() > 1e-9 {
        ((-m[0][1]).atan2(m[0][0]), (-m[1][2]).atan2(m[2][2]))
    } else {
        // cos(pitch) = 0: rows 1 and 2 are [sin(r) sin(p), cos(r), 0], [-cos(r) sin(p), sin(r), 0].
        (0.0, m[2][1].atan2(m[1][1]))
    };
    (yaw.to_degrees(), pitch.to_degrees(), roll.to_degrees())
}

/// Rounds away the last-bit noise of the trigonometry (1e-9 is far below any calibration),
/// so a yaw of 90 is written `90.0`, not `89.99999999999999`, and a focal length of 400 not
/// `400.00000000000006`; -0 becomes 0.
fn clean(v: f64) -> f64 {
    let r = (v * 1e9).round() / 1e9;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// An angle in degrees, cleaned and in (-180, 180] (atan2 gives -180 for a rear camera whose
/// matrix entry is -0).
fn clean_degrees(v: f64) -> f64 {
    let r = clean(v);
    if r <= -180.0 {
        r + 360.0
    } else {
        r
    }
}

impl CarlaCamera {
    /// The rig camera (rigs/ conventions) this CARLA camera is.
    pub fn to_params(&self) -> CameraParams {
        let w = f64::from(self.image_size_x);
        let h = f64::from(self.image_size_y);
        let f = clean(w / (2.0 * (self.fov.to_radians() / 2.0).tan()));
        let mirror = |v: DVec3| DVec3::new(v.x, -v.y, v.z);
        let [fwd, right, up] = unreal_axes(self.roll, self.pitch, self.yaw).map(mirror);
        // Camera (OpenCV) -> vehicle: columns are the camera's x (right), y (down), z (optical axis).
        let a = DMat3::from_cols(right, -up, fwd);
        let (yaw, pitch, roll) = rig_angles(&(a * axis_swap()));
        CameraParams {
            name: self.name.clone(),
            fx: f,
            fy: f,
            px: w / 2.0,
            py: h / 2.0,
            yaw: clean_degrees(yaw),
            pitch: clean_degrees(pitch),
            roll: clean_degrees(roll),
            x_cam: self.x,
            y_cam: if self.y == 0.0 { 0.0 } else { -self.y },
            z_cam: self.z,
        }
    }
}

/// Parses and checks a CARLA rig file: every error names the file, the camera and the key.
pub fn parse_carla_json(text: &str, file: &Path) -> Result<Vec<CarlaCamera>> {
    let err = |key: String, msg: String| Error::Config {
        file: file.to_path_buf(),
        key,
        msg,
    };
    let root: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| err("(json)".into(), format!("not valid JSON: {e}")))?;
    let Some(obj) = root.as_object() else {
        return Err(err(
            "(json)".into(),
            "expected an object with one entry per camera (front, rear, left, right, drone)".into(),
        ));
    };
    for name in obj.keys() {
        if !CARLA_CAMERAS.contains(&name.as_str()) {
            return Err(err(
                name.clone(),
                format!(
                    "unknown camera `{name}`; a CARLA rig has exactly {}",
                    CARLA_CAMERAS.join(", ")
                ),
            ));
        }
    }
    let mut out = Vec::new();
    for name in CARLA_CAMERAS {
        let Some(entry) = obj.get(name) else {
            return Err(err(
                name.into(),
                format!(
                    "camera `{name}` is missing (every one of {} is needed)",
                    CARLA_CAMERAS.join(", ")
                ),
            ));
        };
        let Some(fields) = entry.as_object() else {
            return Err(err(
                name.into(),
                format!(
                    "camera `{name}` must be an object of {}",
                    CARLA_KEYS.join(", ")
                ),
            ));
        };
        let mut v = [0.0f64; 9];
        for (i, key) in CARLA_KEYS.iter().enumerate() {
            let k = format!("{name}.{key}");
            let value = fields
                .get(*key)
                .ok_or_else(|| err(k.clone(), "missing".into()))?;
            let x = value
                .as_f64()
                .ok_or_else(|| err(k.clone(), format!("expected a number, got {value}")))?;
            if !x.is_finite() {
                return Err(err(k, format!("must be a finite number, got {value}")));
            }
            v[i] = x;
        }
        let [x, y, z, roll, pitch, yaw, fov, sx, sy] = v;
        if !(fov > 0.0 && fov < 180.0) {
            return Err(err(
                format!("{name}.fov"),
                format!("the horizontal field of view must be in (0, 180) degrees, got {fov}"),
            ));
        }
        let size = |key: &str, s: f64| -> Result<u32> {
            if s >= 1.0 && s.fract() == 0.0 && s <= f64::from(u16::MAX) {
                Ok(s as u32)
            } else {
                Err(err(
                    format!("{name}.{key}"),
                    format!("must be a whole number of pixels in 1..=65535, got {s}"),
                ))
            }
        };
        let cam = CarlaCamera {
            name: name.to_string(),
            x,
            y,
            z,
            roll,
            pitch,
            yaw,
            fov,
            image_size_x: size("image_size_x", sx)?,
            image_size_y: size("image_size_y", sy)?,
        };
        // The BEV grid is the drone's image of the ground with vehicle x along the columns
        // (docs/geometry.md); only a camera that looks straight down gives that.
        if name == "drone" && (pitch + 90.0).abs() > 1e-6 {
            return Err(err(
                "drone.pitch".into(),
                format!("the drone must look straight down (pitch -90), got {pitch}"),
            ));
        }
        out.push(cam);
    }
    Ok(out)
}

/// One rig YAML file (the keys and order of rigs/), with a comment naming the source.
pub fn to_yaml(p: &CameraParams, source: &str) -> String {
    let mut s = format!("# converted from CARLA camera `{}` of {source}\n", p.name);
    for (key, v) in [
        ("fx", p.fx),
        ("fy", p.fy),
        ("px", p.px),
        ("py", p.py),
        ("yaw", p.yaw),
        ("pitch", p.pitch),
        ("roll", p.roll),
        ("XCam", p.x_cam),
        ("YCam", p.y_cam),
        ("ZCam", p.z_cam),
    ] {
        // `{:?}` keeps a decimal point (`0.0`, `482.0`) like the shipped files, and round-trips.
        s.push_str(&format!("{key}: {v:?}\n"));
    }
    s
}

/// Converts `json` into the rig folder `out` (created if needed; the five YAML files are
/// replaced) and loads it back, so a rig that the runtime would refuse is an error here.
pub fn convert_file(json: &Path, out: &Path) -> Result<Rig> {
    let text = std::fs::read_to_string(json).map_err(|e| Error::io(json, e))?;
    let cams = parse_carla_json(&text, json)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let source = json.display().to_string();
    for cam in &cams {
        let path: PathBuf = out.join(format!("{}.yaml", cam.name));
        std::fs::write(&path, to_yaml(&cam.to_params(), &source))
            .map_err(|e| Error::io(&path, e))?;
    }
    Rig::load(out)
}
