//! The `--rgb` hand-off to the BEV network (issue 20, session 10): the one-hot of the
//! segmenter's argmax, or its class probabilities when the model's metadata file says
//! `"camera_input": "probabilities"` (or `--camera-input` overrides it).
//!
//! References (tests/fixtures/camera_input/, made by training/camera_input_fixtures.py with
//! onnxruntime and numpy, not the runtime): the softmax of onnxruntime's segmenter logits,
//! resized bilinearly to the camera grid's pixels, on tests/fixtures/segformer/shipped_skip's
//! photo; and the BEV network's argmax under onnxruntime with those probabilities / with the
//! one-hot of their argmax as all four cameras.

mod common;

use std::path::{Path, PathBuf};

use bevrt::bev::geometry::CropResize;
use bevrt::bev::imageio::read_rgb8;
use bevrt::bev::palette::Palette;
use bevrt::onnx::npy;
use bevrt::pipeline::run::RgbOptions;
use bevrt::pipeline::segmenter::{default_class_map, default_segmenter, SegScratch, Segmenter};
use bevrt::pipeline::{
    default_model, default_rgb_model, run, CameraInput, Log, OutputOptions, RunOptions,
};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn fixture(name: &str) -> PathBuf {
    root().join("tests/fixtures/camera_input").join(name)
}

fn photo() -> PathBuf {
    root().join("tests/fixtures/segformer/shipped_skip/input.png")
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt-camera_input-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every `STEP`-th row and column of the camera grid (training/camera_input_fixtures.py).
const STEP: usize = 4;

#[test]
fn probabilities_are_the_softmax_of_the_segmenter_logits_at_the_grid_pixels() {
    let palette = Palette::input_default().unwrap();
    let seg = Segmenter::load(&default_segmenter(), &default_class_map(), &palette).unwrap();
    let img = read_rgb8(&photo()).unwrap();
    let mut s = SegScratch::default();
    let (c, grid) = (palette.num_classes(), (128, 256));
    let mut out = vec![0f32; c];
    // Before a frame was segmented there are no logits to read.
    assert!(seg
        .probabilities_into(&mut s, &[0], &[0], c, &mut out)
        .is_err());

    let mut classes = Vec::new();
    seg.segment(&img, &mut s, &mut classes).unwrap();
    let cr = CropResize::new(img.height, img.width, grid.0, grid.1).unwrap();
    let rows: Vec<usize> = cr.src_rows.iter().step_by(STEP).copied().collect();
    let cols: Vec<usize> = cr.src_cols.iter().step_by(STEP).copied().collect();
    let plane = rows.len() * cols.len();
    let mut got = vec![f32::NAN; c * plane];
    seg.probabilities_into(&mut s, &rows, &cols, c, &mut got)
        .unwrap();

    let want = npy::read(&fixture("probs.npy"), false).unwrap().to_tensor();
    assert_eq!(want.shape, vec![c, rows.len(), cols.len()]);
    // The runtime's logits are within 1e-4 of onnxruntime's (tests/segformer.rs); a softmax
    // moves a probability by at most a quarter of a logit change.
    common::assert_close("probabilities", &got, &want.data, 1e-4);
    for (i, &y) in rows.iter().enumerate() {
        for (j, &x) in cols.iter().enumerate() {
            let p: Vec<f32> = (0..c)
                .map(|k| got[k * plane + i * cols.len() + j])
                .collect();
            let sum: f32 = p.iter().sum();
            assert!((sum - 1.0).abs() < 1e-5, "pixel ({y}, {x}): sum {sum}");
            // The most probable class is the one segment() gave the pixel.
            let top = (0..c).fold(0, |b, k| if p[k] > p[b] { k } else { b });
            assert_eq!(top as u8, classes[y * img.width + x], "pixel ({y}, {x})");
        }
    }

    // A class map joining two segmenter classes adds their probabilities.
    let map = temp("map").join("joined.csv");
    let names = palette.class_names();
    let mut csv = String::new();
    for (k, n) in names.iter().enumerate() {
        // truck (4) and bus (5) -> car (3)
        let to = if k == 4 || k == 5 { 3 } else { k };
        csv.push_str(&format!("{k},{n},{to},{}\n", names[to]));
    }
    std::fs::write(&map, csv).unwrap();
    let joined = Segmenter::load(&default_segmenter(), &map, &palette).unwrap();
    let mut s2 = SegScratch::default();
    joined.segment(&img, &mut s2, &mut classes).unwrap();
    let mut got2 = vec![f32::NAN; c * plane];
    joined
        .probabilities_into(&mut s2, &rows, &cols, c, &mut got2)
        .unwrap();
    for at in 0..plane {
        let p = |v: &[f32], k: usize| v[k * plane + at];
        let sum = p(&got, 3) + p(&got, 4) + p(&got, 5);
        assert!((p(&got2, 3) - sum).abs() < 1e-6, "cell {at}");
        assert_eq!((p(&got2, 4), p(&got2, 5)), (0.0, 0.0), "cell {at}");
    }

    // Wrong buffer sizes and pixels outside the frame are errors, not panics.
    assert!(seg
        .probabilities_into(&mut s, &rows, &cols, c, &mut got[1..])
        .is_err());
    assert!(seg
        .probabilities_into(&mut s, &[img.height], &[0], c, &mut out)
        .is_err());
}

#[test]
fn the_metadata_key_chooses_the_hand_off_and_bad_values_are_named() {
    let dir = temp("meta");
    let model = dir.join("net.onnx");
    let meta = dir.join("net.json");
    // No metadata file, or one without the key (every file before session 10): one-hot.
    assert_eq!(CameraInput::of_model(&model).unwrap(), CameraInput::OneHot);
    std::fs::write(&meta, r#"{"model": "net.onnx", "step": 3}"#).unwrap();
    assert_eq!(CameraInput::of_model(&model).unwrap(), CameraInput::OneHot);
    std::fs::write(&meta, r#"{"camera_input": "probabilities"}"#).unwrap();
    assert_eq!(
        CameraInput::of_model(&model).unwrap(),
        CameraInput::Probabilities
    );
    std::fs::write(&meta, r#"{"camera_input": "one_hot"}"#).unwrap();
    assert_eq!(CameraInput::of_model(&model).unwrap(), CameraInput::OneHot);
    for (text, says) in [
        (
            r#"{"camera_input": "soft"}"#,
            "expected \"one_hot\" or \"probabilities\"",
        ),
        (r#"{"camera_input": 1}"#, "got 1"),
        ("[1, 2]", "not a JSON object"),
        ("{not json", "not JSON"),
    ] {
        std::fs::write(&meta, text).unwrap();
        let e = CameraInput::of_model(&model).unwrap_err().to_string();
        assert!(
            e.contains("net.json") && e.contains("camera_input") && e.contains(says),
            "{text}: {e}"
        );
    }
    for (s, c) in [
        ("one_hot", Some(CameraInput::OneHot)),
        ("one-hot", Some(CameraInput::OneHot)),
        ("probabilities", Some(CameraInput::Probabilities)),
        ("soft", None),
    ] {
        assert_eq!(CameraInput::parse(s), c, "{s}");
    }

    // The class-image network keeps the one-hot; so does the photo network, trained on
    // probabilities in session 10 but better on val with the one-hot (46.32 against 46.05 %),
    // whose output biases session 11 tuned on the one-hot (docs/model.md "Photos, session 11").
    assert_eq!(
        CameraInput::of_model(&default_model()).unwrap(),
        CameraInput::OneHot
    );
    assert_eq!(
        CameraInput::of_model(&default_rgb_model()).unwrap(),
        CameraInput::OneHot
    );
}

/// One frame whose four cameras are the fixture photo (in `<camera>-rgb/`, no labels).
fn photo_set(root: &Path) -> PathBuf {
    let set = root.join("set");
    for cam in ["front", "rear", "left", "right"] {
        let d = set.join(format!("{cam}-rgb"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(photo(), d.join("000000.png")).unwrap();
    }
    set
}

/// Runs the set through `model` with `camera_input` (None: the model's metadata decides);
/// returns the BEV classes written and the hand-off the report names.
fn bev_classes(
    set: &Path,
    model: &Path,
    camera_input: Option<CameraInput>,
    out: &Path,
) -> (Vec<u8>, Option<CameraInput>, serde_json::Value) {
    let mut o = RunOptions::new(set);
    o.model = Some(model.to_path_buf());
    o.threads = 2;
    o.log = Log::Off;
    o.rgb = Some(RgbOptions {
        camera_input,
        ..RgbOptions::default()
    });
    o.output = Some(OutputOptions {
        dir: out.to_path_buf(),
        force: false,
        replace_own: false,
        panels: false,
    });
    let report = run(&o).unwrap();
    assert!(report.ok(), "{:?}", report.failed);
    let bev = read_rgb8(&out.join("bev/000000.png")).unwrap();
    let mut classes = Vec::new();
    Palette::bev_default()
        .unwrap()
        .encode_classes(&bev.data, &mut classes)
        .unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let used = report.segmenter.as_ref().and_then(|r| r.camera_input);
    (classes, used, summary)
}

/// Share of cells where `got` equals the fixture's argmax.
fn agreement(got: &[u8], fixture_name: &str) -> f64 {
    let want = npy::read(&fixture(fixture_name), false)
        .unwrap()
        .to_tensor();
    assert_eq!(want.data.len(), got.len(), "{fixture_name}");
    let same = got
        .iter()
        .zip(&want.data)
        .filter(|(g, w)| **g as f32 == **w)
        .count();
    same as f64 / got.len() as f64
}

#[test]
fn rgb_runs_hand_the_network_what_its_metadata_says() {
    let root = temp("run");
    let set = photo_set(&root);
    // The class-image network, once as it ships (no key: one-hot) and once beside a metadata
    // file that says it takes probabilities.
    let plain = default_model();
    let soft_dir = root.join("soft");
    std::fs::create_dir_all(&soft_dir).unwrap();
    let soft = soft_dir.join("net.onnx");
    std::fs::copy(&plain, &soft).unwrap();
    std::fs::write(
        soft_dir.join("net.json"),
        r#"{"camera_input": "probabilities"}"#,
    )
    .unwrap();

    let (hard, used, summary) = bev_classes(&set, &plain, None, &root.join("a"));
    assert_eq!(used, Some(CameraInput::OneHot));
    assert_eq!(summary["segmenter"]["camera_input"], "one_hot");
    let (probs, used, summary) = bev_classes(&set, &soft, None, &root.join("b"));
    assert_eq!(used, Some(CameraInput::Probabilities));
    assert_eq!(summary["segmenter"]["camera_input"], "probabilities");
    // An explicit choice wins over the metadata.
    let (forced, used, _) = bev_classes(&set, &soft, Some(CameraInput::OneHot), &root.join("c"));
    assert_eq!(used, Some(CameraInput::OneHot));
    assert_eq!(forced, hard);

    // Each run matches onnxruntime's network on its own kind of input, and the two kinds
    // differ (296 of 8,192 cells in the fixture), so the test tells them apart.
    let (h_own, h_other) = (
        agreement(&hard, "bev_one_hot.npy"),
        agreement(&hard, "bev_probabilities.npy"),
    );
    let (p_own, p_other) = (
        agreement(&probs, "bev_probabilities.npy"),
        agreement(&probs, "bev_one_hot.npy"),
    );
    eprintln!(
        "one-hot run: {h_own:.4} / {h_other:.4}, probabilities run: {p_own:.4} / {p_other:.4} (own / other reference)"
    );
    assert!(h_own >= 0.998 && p_own >= 0.998, "{h_own} {p_own}");
    assert!(h_other < 0.99 && p_other < 0.99, "{h_other} {p_other}");
}
