//! The fuzz targets' entry points. Each takes arbitrary bytes and runs them through the same
//! library path a real file takes, ending in `Ok` or a clean `Err`; a panic, a hang or an
//! unbounded allocation is the bug (and so is a broken invariant, asserted here). The cargo-fuzz targets (fuzz/fuzz_targets/) and the corpus
//! replay (tests/fuzz_corpus.rs: every file under fuzz/corpus/<target>/ and
//! fuzz/regressions/<target>/) both call [`entry`], so what the fuzzer found stays fixed in CI.
//! docs/reliability.md has the commands and the runs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::bev::frames::{image_stem, match_frames};
use crate::bev::geometry::RigGeometry;
use crate::bev::palette::Palette;
use crate::bev::rig::{CameraParams, Rig};
use crate::{Error, Result};

/// One target: bytes in, `Ok` or a clean error out.
pub type Entry = fn(&[u8]) -> Result<()>;

/// Every target by its name (the file name under fuzz/fuzz_targets/ and the corpus folder).
pub const TARGETS: [(&str, Entry); 8] = [
    ("onnx_import", onnx_import),
    ("npy", npy),
    ("safetensors", safetensors),
    ("rig_yaml", rig_yaml),
    ("palette_csv", palette_csv),
    ("camera_png", camera_image),
    ("camera_jpeg", camera_image),
    ("frame_discovery", frame_discovery),
];

/// The entry of target `name`.
pub fn entry(name: &str) -> Option<Entry> {
    TARGETS.iter().find(|(n, _)| *n == name).map(|(_, f)| *f)
}

/// Model bytes -> import, shape inference with folding, passes, lowering check and memory
/// plan: everything a load does before the GPU ([`crate::session::plan_on_host`]).
pub fn onnx_import(bytes: &[u8]) -> Result<()> {
    let opts = crate::SessionOptions::default();
    crate::session::plan_on_host(bytes, "fuzz input", &opts).map(drop)
}

/// `.npy` bytes -> a host tensor, as `run_onnx --input` reads them (float only, then any dtype).
pub fn npy(bytes: &[u8]) -> Result<()> {
    let path = Path::new("fuzz input.npy");
    let float = crate::onnx::npy::read_bytes(bytes, path, false);
    let Ok(any) = crate::onnx::npy::read_bytes(bytes, path, true) else {
        assert!(float.is_err());
        return Ok(());
    };
    // A float file read as float must read the same with integers allowed (an invariant, so
    // a panic: the fuzzer reports panics, not errors).
    if let Ok(f) = float {
        assert!(f.shape == any.shape && any.dtype() == crate::DType::F32);
    }
    Ok(())
}

/// safetensors bytes -> host tensors, as `ImportOptions::weights` reads them.
pub fn safetensors(bytes: &[u8]) -> Result<()> {
    crate::onnx::import::safetensors_from_bytes(bytes, Path::new("fuzz input.safetensors"))
        .map(drop)
}

/// The shipped rig, loaded once (the other cameras of a fuzzed rig).
fn shipped_rig() -> Result<&'static Rig> {
    static RIG: OnceLock<std::result::Result<Rig, String>> = OnceLock::new();
    RIG.get_or_init(|| Rig::load_default().map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|e| Error::invalid("shipped rig", e.clone()))
}

/// One rig YAML file -> parsed, then checked and turned into geometry twice: as the drone of
/// the shipped rig's cameras, and as the front camera under the shipped drone.
pub fn rig_yaml(bytes: &[u8]) -> Result<()> {
    let text = String::from_utf8_lossy(bytes);
    let shipped = shipped_rig()?;
    let dir = Path::new("fuzz-rig");
    let as_drone = CameraParams::parse(&text, &dir.join("drone.yaml"), "drone")
        .and_then(|drone| Rig::from_params(dir, shipped.cameras.clone(), drone))
        .and_then(|rig| RigGeometry::new(&rig, None));
    let camera = CameraParams::parse(&text, &dir.join("front.yaml"), "front")?;
    let rig = Rig::from_params(dir, vec![camera], shipped.drone.clone())?;
    RigGeometry::new(&rig, None)?;
    as_drone.map(drop)
}

/// The shipped input palette, loaded once.
fn input_palette() -> Result<&'static Palette> {
    static PALETTE: OnceLock<std::result::Result<Palette, String>> = OnceLock::new();
    PALETTE
        .get_or_init(|| Palette::input_default().map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|e| Error::invalid("shipped input palette", e.clone()))
}

/// Palette CSV bytes -> a palette, then the input bytes as pixels through it (classes, one-hot,
/// back to colours) and the class map to the shipped input palette.
pub fn palette_csv(bytes: &[u8]) -> Result<()> {
    let palette = Palette::parse(&String::from_utf8_lossy(bytes), Path::new("fuzz input.csv"))?;
    let rgb = &bytes[..bytes.len() / 3 * 3];
    let mut classes = Vec::new();
    palette.encode_classes(rgb, &mut classes)?;
    let mut one_hot = vec![0.0; palette.num_classes() * classes.len()];
    palette.encode_one_hot(rgb, &mut one_hot)?;
    let mut colours = Vec::new();
    palette.decode(&classes, &mut colours);
    // A palette sharing no class name with the shipped one is a clean error here.
    let _ = palette.class_map_to(input_palette()?);
    Ok(())
}

/// The network grid the camera targets resize to (small: the decode is what is fuzzed).
const CAMERA_GRID: (usize, usize) = (16, 32);

/// Camera image bytes (PNG or JPEG) -> the decode stage: decoded, palette classes, crop and
/// resize to the network grid, one-hot planes (`pipeline::decode`).
pub fn camera_image(bytes: &[u8]) -> Result<()> {
    let mut planes = Vec::new();
    let path = Path::new("fuzz-set/front/0.png");
    crate::pipeline::decode::camera_one_hot(bytes, path, input_palette()?, CAMERA_GRID, &mut planes)
        .map(drop)
}

/// The rig's standard camera folders; a fuzzed set uses the first 1 to 4.
const CAMERAS: [&str; 4] = crate::bev::rig::STANDARD_CAMERAS;

/// Bytes -> a listing of camera folders (and maybe a label folder) -> frame matching, exact or
/// by timestamp (`bev::frames::match_frames`). Byte 0: camera count (1 to 4) and whether a
/// label folder and a sync tolerance exist; bytes 1..9: the tolerance (an f64, any bits); the
/// rest: newline-separated entries, each a folder byte (camera k, or the label folder) and a
/// file name (names a file system cannot hold, with `/` or NUL, are skipped).
pub fn frame_discovery(bytes: &[u8]) -> Result<()> {
    let Some((&head, rest)) = bytes.split_first() else {
        return Ok(());
    };
    let ncam = 1 + (head & 3) as usize;
    let has_labels = head & 4 != 0;
    let tolerance = match rest.get(..8) {
        Some(t) if head & 8 != 0 => t.try_into().ok().map(f64::from_le_bytes),
        _ => None,
    };
    let names = if tolerance.is_some() {
        &rest[8..]
    } else {
        rest
    };
    let dir = Path::new("fuzz-set");
    let mut files: Vec<BTreeMap<String, PathBuf>> = vec![BTreeMap::new(); ncam];
    let mut labels = has_labels.then(BTreeMap::new);
    for line in names.split(|&b| b == b'\n') {
        let Some((&folder, name)) = line.split_first() else {
            continue;
        };
        if name.contains(&b'/') || name.contains(&0) {
            continue;
        }
        let name = String::from_utf8_lossy(name);
        let (sub, map) = match (folder as usize % (ncam + 1), labels.as_mut()) {
            (k, _) if k < ncam => (CAMERAS[k], &mut files[k]),
            (_, Some(l)) => (crate::bev::frames::LABEL_DIR, l),
            _ => continue,
        };
        let path = dir.join(sub).join(&*name);
        if let Some(stem) = image_stem(&path) {
            map.insert(stem.to_string(), path.clone());
        }
    }
    let set = match_frames(dir, &CAMERAS[..ncam], &files, labels.as_ref(), tolerance)?;
    // Every frame names one listed file per camera (an invariant: a panic for the fuzzer).
    for f in &set.frames {
        assert_eq!(f.camera_paths.len(), ncam, "frame `{}`", f.name);
        for (p, m) in f.camera_paths.iter().zip(&files) {
            assert!(
                m.values().any(|v| v == p),
                "frame `{}`: {p:?} not listed",
                f.name
            );
        }
    }
    Ok(())
}
