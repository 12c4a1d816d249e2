//! SegFormer parity (issue 9): SegformerForSemanticSegmentation graphs exported by
//! torch.onnx.export (dynamo at opset 18, dynamo=False at opset 17), a MiT-b0-shaped model at
//! 256x512 and a small one at 72x136 (not a multiple of 32), run by the runtime vs onnxruntime
//! within 1e-4 relative to max |ref|.
//!
//! The fixtures (tests/fixtures/segformer/<case>/, made by training/segformer_fixtures.py) hold
//! the graph with its large initializers as external data in `weights.bin`, which is not
//! committed: this test regenerates it from weights.json with the same SplitMix64 generator
//! (tests/common `Rng`, tests/common/generated.rs `Fixture`) into a temp folder beside a copy of
//! model.onnx, which also exercises the importer's external-data path.

mod common;

use std::collections::HashMap;
use std::path::Path;

use bevrt::onnx::npy;
use bevrt::session::Session;
use bevrt::tensor::Tensor;
use common::generated::{Fixture, Named};
use serde::Deserialize;

/// `blocks`: transformer blocks in the model; each one's attention (with sequence reduction) and
/// Mix-FFN GELU must be fused, whichever exporter wrote the graph.
fn parity(case: &str, blocks: usize) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/segformer")
        .join(case);
    let fixture = Fixture::regenerate(&src, case, "training/segformer_fixtures.py");
    let spec = &fixture.spec;

    let mut session = Session::load(fixture.model()).unwrap_or_else(|e| {
        panic!("{case}: the runtime cannot load this SegFormer export (external data `weights.bin` beside it): {e}")
    });
    let report = session.report();
    println!(
        "{case}: {} nodes imported -> {} after passes, {} dispatches, fusions {:?}",
        report.nodes_imported, report.nodes_final, report.dispatches, report.fusions
    );
    assert_eq!(
        (report.fusions.token_attention, report.fusions.gelu),
        (blocks, blocks),
        "{case}: attention and GELU fusions per block: {:?}",
        report.fusions
    );
    // transformers writes query, key and value as separate Linears: those of one input (key and
    // value on the reduced sequence; all three where a stage has no reduction) are packed into
    // one product per block, and both residual adds per block join their MatMuls.
    assert_eq!(
        (
            report.fusions.canonical.projections_packed,
            report.fusions.epilogue
        ),
        (blocks, 2 * blocks),
        "{case}: packed projections and residual epilogues per block: {:?}",
        report.fusions
    );

    let x = fixture.input();
    let want = fixture.reference();

    let t0 = std::time::Instant::now();
    let out = session
        .run(&HashMap::from([(spec.input.name.clone(), x)]))
        .unwrap_or_else(|e| panic!("{case}: run failed: {e}"));
    println!(
        "{case}: first run {:.0} ms",
        t0.elapsed().as_secs_f64() * 1e3
    );
    let got = out.get(&spec.output.name).unwrap_or_else(|| {
        panic!(
            "{case}: no output `{}` (outputs: {:?})",
            spec.output.name,
            out.keys().collect::<Vec<_>>()
        )
    });
    assert_eq!(got.shape, spec.output.shape, "{case}: logits shape");
    let want = want.data;
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    let err = got
        .data
        .iter()
        .zip(&want)
        .fold(0f32, |m, (g, w)| m.max((g - w).abs()));
    println!(
        "{case}: max |got - ref| = {err:.3e} = {:.3e} x max |ref| ({scale:.4})",
        err / scale
    );
    common::assert_close(&format!("{case} logits"), &got.data, &want, 1e-4);
}

#[test]
fn segformer_b0_256x512_dynamo_matches_onnxruntime() {
    parity("b0_256x512_dynamo", 8);
}

#[test]
fn segformer_b0_256x512_legacy_matches_onnxruntime() {
    parity("b0_256x512_legacy", 8);
}

#[test]
fn segformer_small_72x136_dynamo_matches_onnxruntime() {
    parity("small_72x136_dynamo", 4);
}

#[test]
fn segformer_small_72x136_legacy_matches_onnxruntime() {
    parity("small_72x136_legacy", 4);
}

#[derive(Deserialize)]
struct ShippedSpec {
    model: String,
    input: Named,
    output: Named,
    /// output.npy keeps every `row_step`-th logits row (a small fixture for a large output).
    #[serde(default = "one")]
    row_step: usize,
}

fn one() -> usize {
    1
}

/// A shipped segmenter on one photo-like camera frame (tests/fixtures/segformer/<fixture>/, made
/// by training/segformer_fixtures.py --shipped), vs onnxruntime's logits on the same normalised
/// pixels.
fn shipped(fixture: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("tests/fixtures/segformer").join(fixture);
    let text = std::fs::read_to_string(dir.join("spec.json")).unwrap_or_else(|e| {
        panic!("{fixture}/spec.json: {e} (run training/segformer_fixtures.py --shipped)")
    });
    let spec: ShippedSpec = serde_json::from_str(&text).expect("spec.json");
    let mut session = Session::load(root.join(&spec.model)).unwrap_or_else(|e| {
        panic!(
            "{}: the runtime cannot load the shipped segmenter: {e}",
            spec.model
        )
    });
    let img = image::open(dir.join("input.png"))
        .expect("input.png")
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    assert_eq!(
        spec.input.shape,
        vec![1, 3, h, w],
        "input.png size vs the model's input"
    );
    // (v / 255 - mean) / std in f32, as the Python reference.
    const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
    const STD: [f32; 3] = [0.229, 0.224, 0.225];
    let mut x = vec![0f32; 3 * h * w];
    for (i, p) in img.pixels().enumerate() {
        for c in 0..3 {
            x[c * h * w + i] = (p[c] as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    let x = Tensor::new(spec.input.shape.clone(), x).expect("input tensor");
    let out = session
        .run(&HashMap::from([(spec.input.name.clone(), x)]))
        .expect("run");
    let got = &out[&spec.output.name];
    assert_eq!(got.shape, spec.output.shape, "logits shape");
    let want = npy::read(&dir.join("output.npy"), false)
        .expect("output.npy")
        .to_tensor();
    let (c, lh, lw) = (got.shape[1], got.shape[2], got.shape[3]);
    let kept: Vec<usize> = (0..lh).step_by(spec.row_step).collect();
    assert_eq!(want.shape, vec![1, c, kept.len(), lw], "output.npy shape");
    let got_rows: Vec<f32> = (0..c)
        .flat_map(|k| kept.iter().map(move |&r| (k, r)))
        .flat_map(|(k, r)| {
            got.data[(k * lh + r) * lw..(k * lh + r + 1) * lw]
                .iter()
                .copied()
        })
        .collect();
    common::assert_close("shipped segmenter logits", &got_rows, &want.data, 1e-4);
}

/// weights/segformer_tiny.onnx (training/segformer_train.py, 128x256 -> 32x64 logits).
#[test]
fn shipped_segmenter_matches_onnxruntime() {
    shipped("shipped_tiny");
}

/// weights/segformer_skip_256x512.onnx (training/segformer_hires.py, 256x512 -> 128x256 logits),
/// the default of `run_bev --rgb` / `evaluate --rgb`.
#[test]
fn shipped_skip_segmenter_matches_onnxruntime() {
    shipped("shipped_skip");
}
