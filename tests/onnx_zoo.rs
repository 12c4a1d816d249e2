//! Small multi-node models of the model zoos' activations (tests/fixtures/onnx_zoo, made by
//! training/make_onnx_fixtures.py with onnxruntime as the reference): MobileNetV3's
//! squeeze-excite with HardSigmoid / HardSwish at opset 11 (HardSwish as x * HardSigmoid(x),
//! the opset has no HardSwish) and 14, every new unary op at opsets 11 to 21, PRelu with
//! per-channel and broadcast slopes, the variadic Sum / Mean / Max / Min over 1 to 4 broadcast
//! inputs, float Mod in both modes. Every output within 1e-4 relative to max |ref|.

mod onnx_common;

use std::collections::HashMap;
use std::path::Path;

use bevrt::internals::graph::ir::Data;
use bevrt::onnx::npy;
use bevrt::onnx::proto::*;
use bevrt::session::Session;
use onnx_common::int_attr;
use prost::Message;

fn run_case(dir: &Path) -> Result<usize, String> {
    let mut s = Session::load(dir.join("model.onnx")).map_err(|e| e.to_string())?;
    let mut inputs = HashMap::new();
    for (k, info) in s.inputs().to_vec().iter().enumerate() {
        let t = npy::read(&dir.join(format!("input_{k}.npy")), false).map_err(|e| e.to_string())?;
        inputs.insert(info.name.clone(), t.to_tensor());
    }
    let out = s.run(&inputs).map_err(|e| e.to_string())?;
    let outputs = s.outputs().to_vec();
    for (k, info) in outputs.iter().enumerate() {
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
            // int64 references (ArgMin indices): exact
            Data::I64(v) => {
                if got.data != v.iter().map(|&x| x as f32).collect::<Vec<_>>() {
                    return Err(format!("output {}: integer values differ", info.name));
                }
            }
            Data::F32(w) => onnx_common::close(&got.data, w)
                .map_err(|e| format!("output {}: {e}", info.name))?,
        }
    }
    Ok(outputs.len())
}

#[test]
fn zoo_activation_models_match_onnxruntime() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/onnx_zoo");
    let mut dirs: Vec<_> = std::fs::read_dir(&root)
        .expect("onnx_zoo fixtures")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let names: Vec<String> = dirs
        .iter()
        .map(|d| d.file_name().unwrap().to_string_lossy().to_string())
        .collect();
    for want in [
        "se_hardswish_opset11",
        "se_hardswish_opset14",
        "unary_opset11",
        "unary_opset21",
        "prelu_channel_slope",
        "variadic_broadcast_opset11",
        "mod_fmod0_broadcast_opset28",
    ] {
        assert!(names.iter().any(|n| n == want), "missing fixture {want}");
    }
    let mut failed = Vec::new();
    for (d, name) in dirs.iter().zip(&names) {
        match run_case(d) {
            Ok(n) => println!("ok   {name} ({n} outputs)"),
            Err(e) => {
                println!("FAIL {name}: {e}");
                failed.push(name.clone());
            }
        }
    }
    assert!(failed.is_empty(), "failing fixtures: {failed:?}");
}

/// The squeeze-excite model at opset 11 really is an opset-11 graph of HardSigmoid nodes (no
/// fusion or rewrite hides them), and it matches onnxruntime.
#[test]
fn opset11_squeeze_excite_keeps_its_hard_sigmoids() {
    let dir =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/onnx_zoo/se_hardswish_opset11");
    let bytes = std::fs::read(dir.join("model.onnx")).unwrap();
    let m = ModelProto::decode(bytes.as_slice()).unwrap();
    assert_eq!(m.opset_import[0].version, 11);
    let g = m.graph.unwrap();
    let kinds: Vec<&str> = g.node.iter().map(|n| n.op_type.as_str()).collect();
    assert_eq!(
        kinds.iter().filter(|k| **k == "HardSigmoid").count(),
        3,
        "{kinds:?}"
    );
    assert_eq!(run_case(&dir), Ok(2));
}

fn vi(name: &str, shape: &[i64]) -> ValueInfoProto {
    onnx_common::fixed_info(name, data_type::FLOAT, shape)
}

fn node(
    op: &str,
    name: &str,
    inputs: &[&str],
    output: &str,
    attrs: Vec<AttributeProto>,
) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: name.into(),
        op_type: op.into(),
        attribute: attrs,
        ..Default::default()
    }
}

fn float_attr(name: &str, v: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: attribute_type::FLOAT,
        f: v,
        ..Default::default()
    }
}

/// A model of `nodes` over x [2, 3] and y [3] with graph outputs `outs`.
fn model(nodes: Vec<NodeProto>, outs: &[&str]) -> Vec<u8> {
    onnx_common::model_bytes(
        GraphProto {
            node: nodes,
            name: "g".into(),
            input: vec![vi("x", &[2, 3]), vi("y", &[3])],
            output: outs.iter().map(|o| vi(o, &[2, 3])).collect(),
            ..Default::default()
        },
        13,
    )
}

#[test]
fn bad_attributes_are_load_errors_naming_node_and_op() {
    let bytes = model(
        vec![
            node(
                "Celu",
                "celu_zero",
                &["x"],
                "a",
                vec![float_attr("alpha", 0.0)],
            ),
            node(
                "Mod",
                "mod_two",
                &["x", "y"],
                "b",
                vec![int_attr("fmod", 2)],
            ),
            node(
                "HardSigmoid",
                "hs_inf",
                &["x"],
                "c",
                vec![float_attr("alpha", f32::INFINITY)],
            ),
            node("Elu", "elu_ok", &["x"], "d", vec![float_attr("alpha", 0.5)]),
        ],
        &["a", "b", "c", "d"],
    );
    let e = Session::from_bytes(&bytes)
        .err()
        .expect("bad attributes load")
        .to_string();
    // Every issue at once, each with its node and op.
    for want in [
        "`celu_zero` (Celu): attribute alpha = 0",
        "`mod_two` (Mod): attribute fmod = 2: must be 0 or 1",
        "`hs_inf` (HardSigmoid): attribute alpha = inf: must be finite",
    ] {
        assert!(e.contains(want), "missing {want:?} in: {e}");
    }
    assert!(!e.contains("elu_ok"), "{e}");
}

#[test]
fn prelu_slope_must_broadcast_to_x() {
    // Slope [2, 3] over X [3]: bidirectional broadcasting would give [2, 3]; PRelu's is
    // unidirectional (the slope to X), so this is an error naming the node.
    let mut bytes = ModelProto::decode(
        model(
            vec![node("PRelu", "prelu_wide", &["y", "x"], "p", vec![])],
            &["p"],
        )
        .as_slice(),
    )
    .unwrap();
    bytes.graph.as_mut().unwrap().output[0] = vi("p", &[3]);
    let e = Session::from_bytes(&bytes.encode_to_vec())
        .err()
        .expect("a slope wider than X")
        .to_string();
    assert!(
        e.contains("prelu_wide") && e.contains("PRelu") && e.contains("does not broadcast to X"),
        "{e}"
    );
}
