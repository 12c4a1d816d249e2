//! Session behaviour: bad input gives clear errors (never a panic), unsupported models list
//! every offending node before any GPU work, external data and safetensors weights load,
//! passes fold/fuse/reuse memory, and a steady-state run allocates nothing.

mod onnx_common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use bevrt::internals::graph::ir::HostTensor;
use bevrt::onnx::npy;
use bevrt::onnx::proto::*;
use bevrt::session::{Session, SessionOptions};
use bevrt::tensor::Tensor;
use bevrt::Error;
use onnx_common::{f32_tensor, int_attr, model, node, vi};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/onnx")
        .join(name)
        .join("model.onnx")
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt_onnx_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// y = x * w + b (broadcast over a [2, 3] input).
fn affine_model(inline_w: bool) -> Vec<u8> {
    let w = if inline_w {
        f32_tensor("w", &[3], &[1.0, 2.0, 3.0])
    } else {
        TensorProto {
            name: "w".into(),
            dims: vec![3],
            data_type: data_type::FLOAT,
            data_location: DATA_LOCATION_EXTERNAL,
            external_data: vec![
                StringStringEntryProto {
                    key: "location".into(),
                    value: "weights.bin".into(),
                },
                StringStringEntryProto {
                    key: "offset".into(),
                    value: "4".into(),
                },
                StringStringEntryProto {
                    key: "length".into(),
                    value: "12".into(),
                },
            ],
            ..Default::default()
        }
    };
    model(
        vec![
            node("Mul", "mul", &["x", "w"], &["m"], vec![]),
            node("Add", "add", &["m", "b"], &["y"], vec![]),
        ],
        vec![w, f32_tensor("b", &[3], &[0.5, -0.5, 0.25])],
        vec![vi("x", &[2, 3])],
        vec![vi("y", &[])],
        17,
    )
}

fn x23() -> Tensor {
    Tensor::new(vec![2, 3], vec![1.0, 2.0, 3.0, -1.0, -2.0, -3.0]).expect("shape")
}

fn run1(s: &mut Session, t: Tensor) -> bevrt::Result<Tensor> {
    let name = s.inputs()[0].name.clone();
    let mut out = s.run(&HashMap::from([(name, t)]))?;
    let oname = s.outputs()[0].name.clone();
    Ok(out.remove(&oname).expect("output"))
}

#[test]
fn truncated_and_non_onnx_files_are_clear_errors() {
    let bytes = std::fs::read(fixture("conv_3x3_pad1")).expect("fixture");
    for bad in [
        &bytes[..bytes.len() / 2],
        &b"this is not a model"[..],
        &[][..],
    ] {
        let e = Session::from_bytes(bad).err().expect("must fail");
        assert!(e.to_string().contains("not an ONNX model"), "{e}");
    }
    let e = Session::load("/nonexistent/model.onnx")
        .err()
        .expect("must fail");
    assert!(e.to_string().contains("/nonexistent/model.onnx"), "{e}");
}

#[test]
fn missing_initializer_names_the_node_and_tensor() {
    let m = model(
        vec![node("Mul", "scale", &["x", "w"], &["y"], vec![])],
        vec![],
        vec![vi("x", &[2, 3])],
        vec![vi("y", &[])],
        17,
    );
    let e = Session::from_bytes(&m)
        .err()
        .expect("must fail")
        .to_string();
    assert!(e.contains("scale") && e.contains("`w`"), "{e}");
}

#[test]
fn wrong_input_name_shape_and_missing_input() {
    let mut s = Session::from_bytes(&affine_model(true)).expect("load");
    let e = s
        .run(&HashMap::from([("nope".to_string(), x23())]))
        .expect_err("must fail")
        .to_string();
    assert!(e.contains("nope") && e.contains("\"x\""), "{e}");
    let e = s
        .run(&HashMap::from([("x".to_string(), Tensor::zeros(&[3, 2]))]))
        .expect_err("must fail")
        .to_string();
    assert!(
        e.contains("`x`") && e.contains("[2, 3]") && e.contains("[3, 2]"),
        "{e}"
    );
    let e = s.run(&HashMap::new()).expect_err("must fail").to_string();
    assert!(e.contains("`x`") && e.contains("missing"), "{e}");
    // A declared static shape that the caller contradicts at load time.
    let mut o = SessionOptions::default();
    o.import.input_shapes.insert("x".into(), vec![4, 3]);
    let e = Session::from_bytes_with(&affine_model(true), &o)
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        e.contains("`x`") && e.contains("[2, 3]") && e.contains("[4, 3]"),
        "{e}"
    );
}

#[test]
fn npy_that_is_not_float32_or_is_malformed_is_an_error() {
    let d = tmpdir("npy");
    let p = d.join("ints.npy");
    npy::write(&p, &HostTensor::i64(vec![2], vec![1, 2])).expect("write");
    let e = npy::read(&p, false).expect_err("must fail").to_string();
    assert!(e.contains("ints.npy") && e.contains("float32"), "{e}");
    let g = d.join("garbage.npy");
    std::fs::write(&g, b"\x93NUMPY garbage").expect("write");
    let e = npy::read(&g, false).expect_err("must fail").to_string();
    assert!(e.contains("garbage.npy"), "{e}");
    // Round trip of a float32 file.
    let f = d.join("f.npy");
    npy::write(&f, &HostTensor::f32(vec![2, 2], vec![1.0, -2.0, 3.5, 0.0])).expect("write");
    assert_eq!(
        npy::read(&f, false).expect("read"),
        HostTensor::f32(vec![2, 2], vec![1.0, -2.0, 3.5, 0.0])
    );
    assert_eq!(npy::file_name("a/b:c.d-e_f"), "a_b_c.d-e_f");
}

#[test]
fn unsupported_model_lists_every_offending_node() {
    let m = model(
        vec![
            node("Relu", "ok", &["x"], &["r"], vec![]),
            node("Foo", "mystery", &["r"], &["f"], vec![]),
            node(
                "Resize",
                "aa",
                &["f", "", "s"],
                &["z"],
                vec![int_attr("antialias", 1)],
            ),
            node("NonMaxSuppression", "nms", &["z"], &["y"], vec![]),
        ],
        vec![f32_tensor("s", &[2], &[2.0, 2.0])],
        vec![vi("x", &[2, 3])],
        vec![vi("y", &[])],
        17,
    );
    match Session::from_bytes(&m) {
        Err(Error::Unsupported { items }) => {
            let all = items.join("\n");
            assert_eq!(items.len(), 3, "{all}");
            for want in [
                "`mystery` (Foo)",
                "`aa` (Resize): antialias=1",
                "`nms` (NonMaxSuppression)",
            ] {
                assert!(all.contains(want), "missing {want} in {all}");
            }
            // A data-dependent output shape is named as the reason.
            assert!(all.contains("depends on the input values"), "{all}");
        }
        other => panic!("expected Unsupported, got {:?}", other.err()),
    }
    let old = model(
        vec![node("Relu", "r", &["x"], &["y"], vec![])],
        vec![],
        vec![vi("x", &[2, 3])],
        vec![vi("y", &[])],
        9,
    );
    let e = Session::from_bytes(&old)
        .err()
        .expect("must fail")
        .to_string();
    assert!(e.contains("opset 9") && e.contains("11"), "{e}");
}

#[test]
fn external_data_and_safetensors_weights() {
    let d = tmpdir("ext");
    let mut bin = vec![0u8; 4];
    for v in [1.0f32, 2.0, 3.0] {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(d.join("weights.bin"), &bin).expect("write");
    std::fs::write(d.join("model.onnx"), affine_model(false)).expect("write");
    let mut ext = Session::load(d.join("model.onnx")).expect("load with external data");
    let mut inline = Session::from_bytes(&affine_model(true)).expect("load");
    let a = run1(&mut ext, x23()).expect("run");
    let b = run1(&mut inline, x23()).expect("run");
    assert_eq!(a.data, b.data);
    assert_eq!(a.data, vec![1.5, 3.5, 9.25, -0.5, -4.5, -8.75]);
    // External data without a folder (bytes) is a clear error.
    let e = Session::from_bytes(&affine_model(false))
        .err()
        .expect("must fail")
        .to_string();
    assert!(e.contains("external data"), "{e}");
    // A file shorter than offset + length is a clear error (only the tensor's range is read).
    std::fs::write(d.join("weights.bin"), &bin[..12]).expect("write");
    let e = Session::load(d.join("model.onnx"))
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        e.contains("offset 4 + length 12 is past the end of the file (12 bytes)"),
        "{e}"
    );
    std::fs::write(d.join("weights.bin"), &bin).expect("write");
    // A safetensors file replaces `w` by name.
    let w: Vec<u8> = [10.0f32, 20.0, 30.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![3], &w).expect("view");
    let st = safetensors::serialize([("w", view)], None).expect("serialize");
    std::fs::write(d.join("w.safetensors"), st).expect("write");
    let mut o = SessionOptions::default();
    o.import.weights = Some(d.join("w.safetensors"));
    let mut s = Session::load_with(d.join("model.onnx"), &o).expect("load");
    let c = run1(&mut s, x23()).expect("run");
    assert_eq!(c.data, vec![10.5, 39.5, 90.25, -9.5, -40.5, -89.75]);
}

#[test]
fn steady_state_runs_allocate_nothing_and_are_bit_identical() {
    let dir = fixture("conv_add_relu_fused");
    // Its own context: the counters below are per context, and the other tests of this file
    // create pipelines and buffers on the shared one at the same time.
    let opts = bevrt::session::SessionOptions {
        context: Some(std::sync::Arc::new(
            bevrt::internals::gpu::Context::new().expect("adapter"),
        )),
        ..Default::default()
    };
    let mut s = Session::load_with(&dir, &opts).expect("load");
    let inputs: HashMap<String, Tensor> = s
        .inputs()
        .iter()
        .enumerate()
        .map(|(k, i)| {
            let p = dir.parent().expect("dir").join(format!("input_{k}.npy"));
            (
                i.name.clone(),
                npy::read(&p, false).expect("npy").to_tensor(),
            )
        })
        .collect();
    let first = s.run(&inputs).expect("run");
    let ctx = s.context().clone();
    let (pipes, bufs) = (ctx.pipelines_created(), ctx.buffers_allocated());
    for _ in 0..3 {
        let again = s.run(&inputs).expect("run");
        for (k, t) in &first {
            assert_eq!(t.data, again[k].data, "output {k} differs between runs");
        }
    }
    assert_eq!(
        ctx.pipelines_created(),
        pipes,
        "steady-state runs created pipelines"
    );
    assert_eq!(
        ctx.buffers_allocated(),
        bufs,
        "steady-state runs allocated GPU buffers"
    );
    let f = s.report().fusions;
    assert_eq!((f.conv_residual, f.conv_activation), (1, 1), "{f:?}");
    assert_eq!(s.report().dispatches, 1);
}

#[test]
fn passes_fold_shape_chains_fuse_and_reuse_memory() {
    let s = Session::load(fixture("shape_chain_reshape")).expect("load");
    let r = s.report();
    assert_eq!(
        r.nodes_final, 1,
        "only the Reshape view remains: {:?}",
        r.ops
    );
    assert_eq!(r.dispatches, 0);
    let s = Session::load(fixture("conv_bn_fused")).expect("load");
    assert_eq!(s.report().fusions.batchnorm_into_conv, 1);
    assert_eq!(s.report().ops, vec![("Conv".to_string(), 1)]);
    // A chain of same-shape ops reuses two buffers between input and output.
    let chain: Vec<NodeProto> = (0..6)
        .map(|i| {
            let a = if i == 0 {
                "x".to_string()
            } else {
                format!("t{i}")
            };
            let b = if i == 5 {
                "y".to_string()
            } else {
                format!("t{}", i + 1)
            };
            node(
                if i % 2 == 0 { "Sigmoid" } else { "Tanh" },
                &format!("n{i}"),
                &[&a],
                &[&b],
                vec![],
            )
        })
        .collect();
    let m = model(
        chain,
        vec![],
        vec![vi("x", &[4, 64])],
        vec![vi("y", &[])],
        17,
    );
    // Fused, the chain is one generated kernel (passes::fuse_elementwise); the memory plan is
    // checked on the chain as written.
    let fused = Session::from_bytes(&m).expect("load");
    assert_eq!(
        fused.report().ops,
        vec![("FusedElementwise".to_string(), 1)]
    );
    let unfused = bevrt::session::SessionOptions {
        no_fuse: true,
        ..Default::default()
    };
    let mut s = Session::from_bytes_with(&m, &unfused).expect("load");
    let r = s.report().clone();
    assert_eq!(r.naive_activation_bytes, 7 * 4 * 256);
    assert_eq!(
        r.peak_activation_bytes,
        4 * 4 * 256,
        "input + output + 2 reused: {r:?}"
    );
    let x = Tensor::new(
        vec![4, 64],
        (0..256).map(|i| (i as f32 - 128.0) / 40.0).collect(),
    )
    .expect("shape");
    let y = run1(&mut s, x.clone()).expect("run");
    let want: Vec<f32> = x
        .data
        .iter()
        .map(|&v| {
            let mut v = v;
            for i in 0..6 {
                v = if i % 2 == 0 {
                    1.0 / (1.0 + (-v).exp())
                } else {
                    v.tanh()
                };
            }
            v
        })
        .collect();
    onnx_common::close(&y.data, &want).expect("chain result");
}

#[test]
fn initializers_from_typed_fields_and_raw_data() {
    // Reshape target as int32_data, scale as double_data, bias as raw little-endian float32.
    let shape = TensorProto {
        name: "s".into(),
        dims: vec![2],
        data_type: data_type::INT32,
        int32_data: vec![3, -1],
        ..Default::default()
    };
    let scale = TensorProto {
        name: "k".into(),
        dims: vec![1],
        data_type: data_type::DOUBLE,
        double_data: vec![2.0],
        ..Default::default()
    };
    let raw: Vec<u8> = [0.5f32, -1.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let bias = TensorProto {
        name: "b".into(),
        dims: vec![2],
        data_type: data_type::FLOAT,
        raw_data: raw,
        ..Default::default()
    };
    let m = model(
        vec![
            node("Reshape", "r", &["x", "s"], &["t"], vec![]),
            node("Mul", "m", &["t", "k"], &["u"], vec![]),
            node("Add", "a", &["u", "b"], &["y"], vec![]),
        ],
        vec![shape, scale, bias],
        vec![vi("x", &[2, 3])],
        vec![vi("y", &[])],
        13,
    );
    let mut s = Session::from_bytes(&m).expect("load");
    assert_eq!(s.outputs()[0].shape, vec![3, 2]);
    let y = run1(&mut s, x23()).expect("run");
    assert_eq!(y.data, vec![2.5, 3.0, 6.5, -3.0, -3.5, -7.0]);
    // A raw_data length that does not match the dims is an error naming the tensor.
    let bad = TensorProto {
        name: "b".into(),
        dims: vec![3],
        data_type: data_type::FLOAT,
        raw_data: vec![0; 8],
        ..Default::default()
    };
    let m = model(
        vec![node("Add", "a", &["x", "b"], &["y"], vec![])],
        vec![bad],
        vec![vi("x", &[2, 3])],
        vec![vi("y", &[])],
        13,
    );
    let e = Session::from_bytes(&m)
        .err()
        .expect("must fail")
        .to_string();
    assert!(e.contains("`b`") && e.contains("raw_data"), "{e}");
}
