//! Single-op ONNX fixtures (tests/fixtures/onnx, made by training/make_onnx_fixtures.py with
//! onnxruntime as the reference): every fixture through Session on the GPU, within 1e-4
//! relative to max |ref|.

mod onnx_common;

use std::collections::HashMap;
use std::path::Path;

use bevrt::internals::graph::ir::Data;
use bevrt::onnx::npy;
use bevrt::session::Session;

fn run_case(dir: &Path) -> Result<(), String> {
    let mut s = Session::load(dir.join("model.onnx")).map_err(|e| e.to_string())?;
    let mut inputs = HashMap::new();
    for (k, info) in s.inputs().to_vec().iter().enumerate() {
        let t = npy::read(&dir.join(format!("input_{k}.npy")), false).map_err(|e| e.to_string())?;
        inputs.insert(info.name.clone(), t.to_tensor());
    }
    let out = s.run(&inputs).map_err(|e| e.to_string())?;
    for (k, info) in s.outputs().iter().enumerate() {
        let want =
            npy::read(&dir.join(format!("output_{k}.npy")), true).map_err(|e| e.to_string())?;
        let got = &out[&info.name];
        if got.shape != want.shape {
            return Err(format!(
                "output {}: shape {:?}, expected {:?}",
                info.name, got.shape, want.shape
            ));
        }
        match &want.data {
            Data::I64(v) => {
                let w: Vec<f32> = v.iter().map(|&x| x as f32).collect();
                if got.data != w {
                    return Err(format!("output {}: indices differ", info.name));
                }
            }
            Data::F32(w) => onnx_common::close(&got.data, w)
                .map_err(|e| format!("output {}: {e}", info.name))?,
        }
    }
    Ok(())
}

#[test]
fn onnx_single_op_fixtures_match_onnxruntime() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/onnx");
    let mut dirs: Vec<_> = std::fs::read_dir(&root)
        .expect("fixtures dir")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    assert!(
        dirs.len() >= 80,
        "expected the generated fixtures, found {}",
        dirs.len()
    );
    let mut failed = Vec::new();
    for d in &dirs {
        let name = d
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        match run_case(d) {
            Ok(()) => println!("ok   {name}"),
            Err(e) => {
                println!("FAIL {name}: {e}");
                failed.push(name);
            }
        }
    }
    println!(
        "{} of {} fixtures pass",
        dirs.len() - failed.len(),
        dirs.len()
    );
    assert!(failed.is_empty(), "failing fixtures: {failed:?}");
}
