//! The two graph fusions of the uNetXST-style models: GridSample-from-homography -> IpmWarp and
//! the multi-head attention core -> TokenAttention. The fused op is checked against its CPU
//! twin; fused sessions against the unfused session (SessionOptions::no_fuse) and the committed
//! onnxruntime references, within 1e-4 relative to max |ref|; the matchers against graphs that
//! must not fuse.

mod common;
mod onnx_common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use bevrt::internals::graph::ir::{DType, Op, Unary};
use bevrt::internals::graph::passes::fuse;
use bevrt::internals::ops::token_attention::TokenAttention;
use bevrt::internals::ops::{self as ops_mod, Op as _};
use bevrt::onnx::{self, npy};
use bevrt::session::{optimize, Session, SessionOptions};
use bevrt::tensor::Tensor;
use common::{ctx, Rng};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn gpu_op(op: &TokenAttention, inputs: &[&Tensor]) -> Tensor {
    let ctx = ctx();
    let up: Vec<_> = inputs
        .iter()
        .map(|t| ctx.upload(t).expect("upload"))
        .collect();
    let refs: Vec<_> = up.iter().collect();
    let out = ops_mod::run(&ctx, op, &refs).expect("run");
    ctx.download(&out[0]).expect("download")
}

#[test]
fn token_attention_matches_cpu_twin() {
    let mut rng = Rng::new(31);
    // (n, t, tk, C, heads): the shipped model's levels, head dims that are not multiples of 4,
    // more than 8 vec4s per head (two output chunks), more queries than one workgroup, and
    // keys from a reduced sequence (tk < t, SegFormer's efficient attention; tk = 1 too).
    let cases = [
        (6, 16, 16, 16, 1),
        (3, 16, 16, 64, 4),
        (2, 16, 16, 128, 8),
        (4, 16, 16, 4, 1),
        (2, 7, 7, 12, 3),
        (3, 5, 5, 10, 2),
        (2, 9, 9, 80, 1),
        (1, 70, 70, 24, 2),
        (1, 612, 8, 16, 1),
        (2, 70, 9, 64, 2),
        (1, 33, 1, 20, 5),
        // the 8-lane subgroup kernel (D % 4 == 0, D <= 32; the cases above with such heads too,
        // T = 7, 9, 33, 70 with lanes past T): keys not a multiple of 8, the largest head, a
        // second query block with whole subgroups past T, a single key, Swin's 49-token windows
        // (56 lanes, 7 past T) with 3 heads of 32
        (2, 24, 13, 32, 1),
        (4, 49, 49, 96, 3),
        (1, 72, 72, 24, 1),
        (1, 8, 1, 8, 2),
    ];
    for (n, t, tk, c, heads) in cases {
        let d = c / heads;
        let scale = 1.0 / (d as f32).sqrt();
        let op = TokenAttention::new(heads, scale);
        // Scaled up so the softmax is far from uniform.
        let mut mk = |rows: usize, s: f32| {
            let mut x = rng.tensor(&[n, rows, c]);
            x.data.iter_mut().for_each(|v| *v *= s);
            x
        };
        let (q, k, v) = (mk(t, 3.0), mk(tk, 3.0), mk(tk, 1.0));
        let want = op.cpu(&[&q, &k, &v]).expect("cpu").remove(0);
        let got = gpu_op(&op, &[&q, &k, &v]);
        assert_eq!(got.shape, vec![n, t, c]);
        common::assert_close(
            &format!("token attention n{n} t{t} tk{tk} C{c} heads{heads}"),
            &got.data,
            &want.data,
            1e-5,
        );
    }
}

#[test]
fn token_attention_twin_is_softmax_weighted_mean() {
    // Identical keys: uniform weights, so every query gets the mean of v over the tokens.
    let (n, t, c) = (2, 5, 6);
    let mut rng = Rng::new(7);
    let q = rng.tensor(&[n, t, c]);
    let k = Tensor::new(vec![n, t, c], vec![0.5; n * t * c]).unwrap();
    let v = rng.tensor(&[n, t, c]);
    let op = TokenAttention::new(2, 0.7);
    let out = op.cpu(&[&q, &k, &v]).expect("cpu").remove(0);
    let gpu = gpu_op(&op, &[&q, &k, &v]);
    for b in 0..n {
        for ch in 0..c {
            let mean: f32 = (0..t).map(|j| v.data[(b * t + j) * c + ch]).sum::<f32>() / t as f32;
            for i in 0..t {
                let at = (b * t + i) * c + ch;
                assert!((out.data[at] - mean).abs() < 1e-6, "cpu twin at {at}");
                assert!((gpu.data[at] - mean).abs() < 1e-5, "gpu at {at}");
            }
        }
    }
    // Bad shapes are errors, not panics.
    let bad = Tensor::new(vec![n, t, c + 1], vec![0.0; n * t * (c + 1)]).unwrap();
    assert!(op.cpu(&[&q, &k, &bad]).is_err());
    assert!(TokenAttention::new(4, 1.0)
        .output_shapes(&[&[n, t, c], &[n, t, c], &[n, t, c]])
        .is_err());
}

/// The shipped model's inputs: random one-hot cameras and the trained homographies.
fn shipped_inputs(s: &Session) -> HashMap<String, Tensor> {
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("weights/homographies_64x128.json"))
            .expect("homographies json"),
    )
    .expect("json");
    let mut hs = Vec::new();
    for cam in ["front", "rear", "left", "right"] {
        let m = &json["cameras"][cam]["bev_to_camera_normalized"];
        for r in 0..3 {
            for c in 0..3 {
                hs.push(m[r][c].as_f64().expect("matrix entry") as f32);
            }
        }
    }
    let mut rng = Rng::new(2024);
    let mut inputs = HashMap::new();
    for i in s.inputs() {
        let t = if i.name == "homographies" {
            Tensor::new(i.shape.clone(), hs.clone()).unwrap()
        } else {
            let (c, hw) = (i.shape[1], i.shape[2] * i.shape[3]);
            let mut d = vec![0f32; c * hw];
            for p in 0..hw {
                d[rng.below(c) * hw + p] = 1.0;
            }
            Tensor::new(i.shape.clone(), d).unwrap()
        };
        inputs.insert(i.name.clone(), t);
    }
    inputs
}

fn golden_inputs(name: &str, s: &Session) -> HashMap<String, Tensor> {
    let dir = root().join("tests/fixtures/golden").join(name);
    s.inputs()
        .iter()
        .map(|i| {
            let t = npy::read(&dir.join(format!("{}.npy", i.name)), false).expect("input npy");
            (i.name.clone(), t.to_tensor())
        })
        .collect()
}

fn golden_expected(name: &str, output: &str) -> Vec<f32> {
    let p = root()
        .join("tests/fixtures/golden")
        .join(name)
        .join("expected")
        .join(format!("{}.npy", npy::file_name(output)));
    npy::read(&p, false).expect("expected npy").as_f32()
}

/// Loads `model` fused and unfused, runs both on the same inputs, checks the fusion counts, that
/// no GridSample / Softmax is left when fused, and that the outputs agree (and match the
/// onnxruntime references when given).
fn compare(model: &Path, golden: Option<&str>, warps: usize, attentions: usize) {
    let mut fused = Session::load(model).unwrap_or_else(|e| panic!("{}: {e}", model.display()));
    let opts = SessionOptions {
        no_fuse: true,
        ..Default::default()
    };
    let mut plain = Session::load_with(model, &opts).expect("unfused load");
    let r = fused.report().clone();
    println!(
        "{}: fused {} nodes / {} dispatches, unfused {} / {}; {:?}",
        model.display(),
        r.nodes_final,
        r.dispatches,
        plain.report().nodes_final,
        plain.report().dispatches,
        r.fusions
    );
    assert_eq!(r.fusions.ipm_warp, warps, "{:?}", r.fusions);
    assert_eq!(r.fusions.token_attention, attentions, "{:?}", r.fusions);
    let count = |ops: &[(String, usize)], k: &str| {
        ops.iter()
            .find(|(o, _)| o == k)
            .map(|(_, n)| *n)
            .unwrap_or(0)
    };
    assert_eq!(count(&r.ops, "IpmWarp"), warps);
    assert_eq!(count(&r.ops, "TokenAttention"), attentions);
    if warps > 0 {
        assert_eq!(count(&r.ops, "GridSample"), 0, "{:?}", r.ops);
        // (Div also appears in the exact GELU, Clip and Slice only in the grid chain.)
        assert_eq!(count(&r.ops, "Clip"), 0, "grid chain left: {:?}", r.ops);
        assert_eq!(count(&r.ops, "Slice"), 0, "grid chain left: {:?}", r.ops);
    }
    if attentions > 0 {
        assert_eq!(count(&r.ops, "Softmax"), 0, "{:?}", r.ops);
    }
    assert!(r.dispatches < plain.report().dispatches);
    let inputs = match golden {
        Some(name) => golden_inputs(name, &fused),
        None => shipped_inputs(&fused),
    };
    let a = fused.run(&inputs).expect("fused run");
    let b = plain.run(&inputs).expect("unfused run");
    // Bit-identical on a rerun after the other session ran (no shared buffers, deterministic).
    let again = fused.run(&inputs).expect("fused rerun");
    for o in fused.outputs() {
        let (got, base) = (&a[&o.name], &b[&o.name]);
        assert_eq!(got.shape, base.shape);
        assert_eq!(got.data, again[&o.name].data, "{}: rerun differs", o.name);
        onnx_common::close(&got.data, &base.data)
            .unwrap_or_else(|e| panic!("{}: {} fused vs unfused: {e}", model.display(), o.name));
        if let Some(name) = golden {
            let want = golden_expected(name, &o.name);
            onnx_common::close(&got.data, &want)
                .unwrap_or_else(|e| panic!("{name}: {} fused vs onnxruntime: {e}", o.name));
        }
    }
}

#[test]
fn golden_unetxst_fuses_warps_and_attention() {
    compare(
        &root().join("tests/fixtures/golden/unetxst_tiny.onnx"),
        Some("unetxst_tiny"),
        4,
        4,
    );
}

/// The fifth GridSample (the one-hot cameras warped onto the output grid) fuses too.
#[test]
fn golden_unetxst_2x_fuses_five_warps() {
    compare(
        &root().join("tests/fixtures/golden/unetxst2x_tiny.onnx"),
        Some("unetxst2x_tiny"),
        5,
        4,
    );
}

#[test]
fn golden_unet_has_nothing_to_fuse_and_still_matches() {
    compare(
        &root().join("tests/fixtures/golden/unet_tiny.onnx"),
        Some("unet_tiny"),
        0,
        0,
    );
}

#[test]
fn shipped_model_fuses_warps_and_attention() {
    // four level warps and the IPM skip (the one-hot cameras onto the output grid)
    compare(&root().join("weights/bev_unetxst.onnx"), None, 5, 4);
}

/// The optimized (unfused) IR of the golden uNetXST model, for matcher tests.
fn unfused_graph() -> bevrt::internals::graph::Graph {
    let path = root().join("tests/fixtures/golden/unetxst_tiny.onnx");
    let model = onnx::load(&path, &Default::default()).expect("load");
    let opts = SessionOptions {
        no_fuse: true,
        ..Default::default()
    };
    optimize(model, &opts).expect("optimize").0
}

#[test]
fn matchers_reject_lookalikes() {
    let base = unfused_graph();
    let mut g = base.clone();
    let st = fuse::run(&mut g);
    assert_eq!((st.ipm_warp, st.token_attention), (4, 4), "{st:?}");

    // Cell centres off by 1e-4 at one level: that warp stays a GridSample.
    let mut g = base.clone();
    let cid = g
        .nodes
        .iter()
        .filter(|n| matches!(n.op, Op::MatMul(_)) && n.inputs.len() == 2)
        .find_map(|n| {
            let c = n.input(0)?;
            (g.konst(c).is_some() && g.shape(c).len() == 2 && g.shape(c)[1] == 3).then_some(c)
        })
        .expect("a centres constant");
    let mut t = g.konst(cid).expect("const").clone();
    if let bevrt::internals::graph::Data::F32(v) = &mut t.data {
        v[3] += 1e-4;
    }
    g.set_const(cid, t);
    let st = fuse::run(&mut g);
    assert_eq!((st.ipm_warp, st.token_attention), (3, 4), "{st:?}");

    // A Clip that really clamps (eps 0.5, or a finite max) is no z guard: nothing fuses.
    for bounds in [(0.5, f32::INFINITY), (1e-6, 10.0)] {
        let mut g = base.clone();
        for n in &mut g.nodes {
            if let Op::Unary(Unary::Clip { .. }) = n.op {
                n.op = Op::Unary(Unary::Clip {
                    min: bounds.0,
                    max: bounds.1,
                });
            }
        }
        let st = fuse::run(&mut g);
        assert_eq!(st.ipm_warp, 0, "clip {bounds:?}: {st:?}");
    }

    // Attention probabilities read elsewhere (a second reader of the Softmax): not fused.
    let mut g = base.clone();
    let sm = g
        .nodes
        .iter()
        .position(|n| matches!(n.op, Op::Softmax { .. }))
        .expect("softmax");
    let p = g.nodes[sm].outputs[0];
    g.outputs.push(p);
    g.output_names.push("probs".into());
    let st = fuse::run(&mut g);
    assert_eq!(st.token_attention, 3, "{st:?}");

    // A softmax over another axis is no attention core: not fused.
    let mut g = base.clone();
    for n in &mut g.nodes {
        if matches!(n.op, Op::Softmax { .. }) {
            n.op = Op::Softmax(bevrt::internals::ops::softmax::Softmax::new(2));
        }
    }
    let st = fuse::run(&mut g);
    assert_eq!(st.token_attention, 0, "softmax over axis 2: {st:?}");

    // Every Erf of the exported exact GELU fuses; with 0.6 in place of the 0.5 none does.
    let erfs = base
        .nodes
        .iter()
        .filter(|n| n.op == Op::Unary(Unary::Erf))
        .count();
    assert!(erfs > 0, "the golden model's MLPs use exact GELU");
    let mut g = base.clone();
    assert_eq!(fuse::run(&mut g).gelu, erfs);
    let mut g = base.clone();
    for id in 0..g.values.len() {
        let half = g
            .konst(id)
            .is_some_and(|t| t.numel() == 1 && t.dtype() == DType::F32 && t.as_f32()[0] == 0.5);
        if half {
            g.set_const(
                id,
                bevrt::internals::graph::HostTensor::f32(vec![], vec![0.6]),
            );
        }
    }
    let st = fuse::run(&mut g);
    assert_eq!(st.gelu, 0, "x * 0.6 * (1 + erf): {st:?}");
}

/// Regression: a plan used to drop its intermediate and constant buffers after compiling
/// (bind groups do not own pooled buffers), so loading a second session handed them out again
/// and corrupted the first one's results.
#[test]
fn a_second_session_leaves_the_first_intact() {
    let model = root().join("tests/fixtures/golden/unet_tiny.onnx");
    let mut first = Session::load(&model).expect("load");
    let inputs = golden_inputs("unet_tiny", &first);
    let want = golden_expected("unet_tiny", "logits");
    let before = first
        .run(&inputs)
        .expect("run")
        .remove("logits")
        .expect("logits");
    onnx_common::close(&before.data, &want).expect("first session vs onnxruntime");
    let opts = SessionOptions {
        no_fuse: true,
        ..Default::default()
    };
    let mut second = Session::load_with(&model, &opts).expect("second load");
    let after = first
        .run(&inputs)
        .expect("rerun")
        .remove("logits")
        .expect("logits");
    assert_eq!(
        before.data, after.data,
        "the second load changed the first session"
    );
    let other = second
        .run(&inputs)
        .expect("second run")
        .remove("logits")
        .expect("logits");
    onnx_common::close(&other.data, &want).expect("second session vs onnxruntime");
}
