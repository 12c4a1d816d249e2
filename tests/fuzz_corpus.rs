//! Replays the committed fuzz seeds (fuzz/corpus/<target>/) and every input a fuzz run found
//! crashing, kept after its fix (fuzz/regressions/<target>/), through the same library entry
//! the cargo-fuzz targets call (`bevrt::internals::fuzzing`): each must end in Ok or a clean
//! error, never a panic. CI runs this; the fuzzers themselves run by hand (docs/reliability.md).

use std::path::{Path, PathBuf};

use bevrt::internals::fuzzing::{entry, TARGETS};

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    v.sort();
    v
}

/// Runs every file of `kind/<target>/` through its target; returns how many ran, and the
/// files that panicked with their messages.
fn replay(kind: &str) -> (usize, Vec<String>) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz")
        .join(kind);
    let mut ran = 0;
    let mut panics = Vec::new();
    for (target, run) in TARGETS {
        for f in files(&root.join(target)) {
            let bytes = std::fs::read(&f).unwrap();
            ran += 1;
            if let Err(p) = std::panic::catch_unwind(|| run(&bytes)) {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                panics.push(format!("{target}: {}: {msg}", f.display()));
            }
        }
    }
    (ran, panics)
}

#[test]
fn seed_corpus_replays_without_panic() {
    let (ran, panics) = replay("corpus");
    assert!(panics.is_empty(), "panicked:\n{}", panics.join("\n"));
    // Every target has seeds, so a moved folder cannot turn this into a test of nothing.
    for (target, _) in TARGETS {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fuzz/corpus")
            .join(target);
        assert!(!files(&dir).is_empty(), "no seeds in {}", dir.display());
    }
    assert!(ran >= TARGETS.len());
}

#[test]
fn fixed_crash_inputs_replay_without_panic() {
    let (_, panics) = replay("regressions");
    assert!(panics.is_empty(), "panicked:\n{}", panics.join("\n"));
}

#[test]
fn seeds_of_real_files_are_accepted() {
    // The seeds made from the shipped files must pass, not only fail cleanly: otherwise the
    // fuzzer would start from inputs that never reach the code past the first check.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for (target, name) in [
        ("onnx_import", "unary_relu.onnx"),
        ("onnx_import", "reshape_zero_minus1.onnx"),
        ("npy", "f32_2x3.npy"),
        ("npy", "i64_3.npy"),
        ("safetensors", "f32_i64.safetensors"),
        ("rig_yaml", "front.yaml"),
        ("palette_csv", "cam2bev_input_10.csv"),
        ("camera_png", "rgb.png"),
        ("camera_png", "indexed.png"),
        ("frame_discovery", "exact_4cam_labels"),
        ("frame_discovery", "sync_2cam"),
    ] {
        let bytes = std::fs::read(dir.join(target).join(name)).unwrap();
        let run = entry(target).unwrap();
        if let Err(e) = run(&bytes) {
            panic!("{target}/{name}: {e}");
        }
    }
}

// Size fields must not drive allocations: each of these is a few bytes asking for terabytes,
// refused with an error that names the tensor, file or key (before any allocation).

mod onnx_common;
use bevrt::onnx::proto::{data_type as dt, GraphProto, NodeProto, TensorProto};
use onnx_common::{fixed_info, model_bytes};

fn plan_err(graph: GraphProto) -> String {
    let bytes = model_bytes(graph, 17);
    let opts = bevrt::SessionOptions::default();
    match bevrt::session::plan_on_host(&bytes, "limit test", &opts) {
        Ok(_) => panic!("planned a model over the element limit"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn huge_initializer_dims_are_refused_before_reading() {
    let w = TensorProto {
        name: "w".into(),
        dims: vec![1 << 31, 1 << 31, 4],
        data_type: dt::FLOAT,
        ..Default::default()
    };
    let msg = plan_err(GraphProto {
        initializer: vec![w],
        output: vec![fixed_info("w", dt::FLOAT, &[1])],
        ..Default::default()
    });
    assert!(
        msg.contains("tensor `w`") && msg.contains("elements"),
        "{msg}"
    );
}

#[test]
fn huge_graph_input_is_refused() {
    let msg = plan_err(GraphProto {
        node: vec![NodeProto {
            op_type: "Relu".into(),
            input: vec!["x".into()],
            output: vec!["y".into()],
            ..Default::default()
        }],
        input: vec![fixed_info("x", dt::FLOAT, &[1 << 40, 1 << 40])],
        output: vec![fixed_info("y", dt::FLOAT, &[1 << 40, 1 << 40])],
        ..Default::default()
    });
    assert!(
        msg.contains("graph input `x`") && msg.contains("elements"),
        "{msg}"
    );
}

#[test]
fn constant_of_shape_over_the_limit_is_refused_not_folded() {
    let shape = TensorProto {
        name: "s".into(),
        dims: vec![3],
        data_type: dt::INT64,
        int64_data: vec![100_000, 100_000, 100],
        ..Default::default()
    };
    let msg = plan_err(GraphProto {
        node: vec![NodeProto {
            name: "big".into(),
            op_type: "ConstantOfShape".into(),
            input: vec!["s".into()],
            output: vec!["y".into()],
            ..Default::default()
        }],
        initializer: vec![shape],
        output: vec![fixed_info("y", dt::FLOAT, &[100_000, 100_000, 100])],
        ..Default::default()
    });
    assert!(msg.contains("`big`") && msg.contains("output `y`"), "{msg}");
}

#[test]
fn npy_header_with_a_huge_shape_is_refused() {
    let header =
        "{'descr': '<f4', 'fortran_order': False, 'shape': (1099511627776, 1099511627776), }";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    let pad = (64 - (10 + header.len() + 1) % 64) % 64;
    let text = format!("{header}{}\n", " ".repeat(pad));
    bytes.extend((text.len() as u16).to_le_bytes());
    bytes.extend(text.as_bytes());
    let e = bevrt::onnx::npy::read_bytes(&bytes, Path::new("big.npy"), true).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("big.npy") && msg.contains("elements"), "{msg}");
}

/// A PNG chunk: length, type, data, CRC-32 over type and data.
fn png_chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut crc = 0xffff_ffffu32;
    for &b in kind.iter().chain(data) {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    let mut c = (data.len() as u32).to_be_bytes().to_vec();
    c.extend(kind);
    c.extend(data);
    c.extend((!crc).to_be_bytes());
    c
}

#[test]
fn png_header_with_huge_dimensions_is_refused() {
    let mut ihdr = 100_000u32.to_be_bytes().to_vec();
    ihdr.extend(100_000u32.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]); // 8-bit RGB
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(png_chunk(b"IHDR", &ihdr));
    png.extend(png_chunk(b"IEND", &[]));
    let e = bevrt::bev::imageio::decode_rgb8(&png, Path::new("front/0.png")).unwrap_err();
    assert!(e.to_string().contains("front/0.png"), "{e}");
    // The decode path's entry gives the same clean error.
    assert!(entry("camera_png").unwrap()(&png).is_err());
}

#[test]
fn rig_principal_point_beyond_the_image_limit_is_refused() {
    let text = "fx: 100\nfy: 100\npx: 1e9\npy: 300\nyaw: 0\npitch: -90\nroll: 0\nXCam: 0\nYCam: 0\nZCam: 50\n";
    let dir = Path::new("rig");
    let drone =
        bevrt::bev::rig::CameraParams::parse(text, &dir.join("drone.yaml"), "drone").unwrap();
    let rig = bevrt::bev::rig::Rig::load_default().unwrap();
    let e = bevrt::bev::rig::Rig::from_params(dir, rig.cameras, drone).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("drone.yaml") && msg.contains("`px`"), "{msg}");
}

#[test]
fn npy_header_of_nested_brackets_is_refused_before_parsing() {
    // A fuzz finding: npyz's parser took seconds on this 155-byte header of unbalanced braces.
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions/npy/nested_braces_slow_header.npy");
    let bytes = std::fs::read(&path).unwrap();
    let start = std::time::Instant::now();
    let e = bevrt::onnx::npy::read_bytes(&bytes, &path, true).unwrap_err();
    assert!(e.to_string().contains("nested deeper"), "{e}");
    assert!(start.elapsed().as_secs_f64() < 1.0);
}

#[test]
fn png_palette_of_partial_entries_is_a_clean_error() {
    // A fuzz finding: png 0.18.1 panicked expanding an indexed image whose PLTE held 32 bytes.
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions/camera_png/palette_not_whole_entries.png");
    let bytes = std::fs::read(&path).unwrap();
    let e = bevrt::bev::imageio::decode_rgb8(&bytes, &path).unwrap_err();
    assert!(e.to_string().contains("PNG palette of 32 bytes"), "{e}");
}
