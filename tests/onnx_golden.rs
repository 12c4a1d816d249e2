//! Golden models exported from PyTorch (tests/fixtures/golden, written by training/golden.py):
//! a 4-camera uNetXST-style network and a plain 4-camera U-Net, run through Session on the GPU
//! and compared with onnxruntime's outputs within the manifest's tolerance (1e-4 relative to
//! max |ref|).

mod onnx_common;

use std::collections::HashMap;
use std::path::Path;

use bevrt::onnx::npy;
use bevrt::session::Session;

fn check(name: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/golden");
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("manifest.json")).expect("manifest"),
    )
    .expect("json");
    let entry = &manifest[name];
    let model = root.join(entry["model"].as_str().expect("model file"));
    let mut s = Session::load(&model).unwrap_or_else(|e| panic!("{name}: {e}"));
    let dir = root.join(name);
    let mut inputs = HashMap::new();
    for i in s.inputs() {
        let t = npy::read(&dir.join(format!("{}.npy", i.name)), false).expect("input npy");
        inputs.insert(i.name.clone(), t.to_tensor());
    }
    let out = s.run(&inputs).unwrap_or_else(|e| panic!("{name}: {e}"));
    for o in s.outputs() {
        let want = npy::read(
            &dir.join("expected")
                .join(format!("{}.npy", npy::file_name(&o.name))),
            false,
        )
        .expect("expected npy");
        let got = &out[&o.name];
        assert_eq!(got.shape, want.shape, "{name}: output {}", o.name);
        onnx_common::close(&got.data, &want.as_f32())
            .unwrap_or_else(|e| panic!("{name}: output {}: {e}", o.name));
    }
    println!("{name}: {:?}", s.report());
}

#[test]
fn golden_unet_matches_onnxruntime() {
    check("unet_tiny");
}

#[test]
fn golden_unetxst_matches_onnxruntime() {
    check("unetxst_tiny");
}

/// Cameras at twice the grid: a stride-2 stem and a GridSample whose input is larger than its
/// grid (the IPM skip), the shape of the shipped network since session 4.
#[test]
fn golden_unetxst_2x_cameras_matches_onnxruntime() {
    check("unetxst2x_tiny");
}
