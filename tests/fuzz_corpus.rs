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
