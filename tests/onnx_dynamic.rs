//! Models with dynamic inputs: symbolic dims resolved from each run's inputs (a plan per
//! distinct shape, cached with an LRU bound), shape-deciding and integer inputs given at run
//! time (a plan per distinct value), typed inputs, and the errors that name the input.

mod common;
mod onnx_common;

use std::collections::HashMap;

use bevrt::onnx::proto::*;
use bevrt::session::{Session, SessionOptions};
use bevrt::{DType, HostTensor, Tensor};
use common::Rng;

/// A tensor type with fixed (`Some`) and symbolic (`None`) dims.
fn vi(name: &str, elem: i32, dims: &[Option<i64>]) -> ValueInfoProto {
    onnx_common::value_info(name, elem, dims)
}

fn node(op: &str, inputs: &[&str], outputs: &[&str], attrs: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: outputs.iter().map(|s| s.to_string()).collect(),
        name: format!("{op}_{}", outputs[0]),
        op_type: op.into(),
        attribute: attrs,
        ..Default::default()
    }
}

fn model(nodes: Vec<NodeProto>, inits: Vec<TensorProto>, inputs: Vec<ValueInfoProto>) -> Vec<u8> {
    onnx_common::model_bytes(
        GraphProto {
            node: nodes,
            name: "g".into(),
            initializer: inits,
            input: inputs,
            output: vec![vi("y", data_type::FLOAT, &[])],
            ..Default::default()
        },
        17,
    )
}

/// y = relu(conv3x3(x, w) + b), x [N, 2, H, W] with N, H, W symbolic.
fn conv_model(w: &[f32], b: &[f32]) -> Vec<u8> {
    let pads = AttributeProto {
        name: "pads".into(),
        r#type: attribute_type::INTS,
        ints: vec![1, 1, 1, 1],
        ..Default::default()
    };
    let t = |name: &str, dims: &[i64], v: &[f32]| TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: data_type::FLOAT,
        float_data: v.to_vec(),
        ..Default::default()
    };
    model(
        vec![
            node("Conv", &["x", "w", "b"], &["c"], vec![pads]),
            node("Relu", &["c"], &["y"], vec![]),
        ],
        vec![t("w", &[3, 2, 3, 3], w), t("b", &[3], b)],
        vec![vi("x", data_type::FLOAT, &[None, Some(2), None, None])],
    )
}

/// The conv's reference, written out directly.
fn conv_ref(x: &Tensor, w: &[f32], b: &[f32]) -> Vec<f32> {
    let [n, ci, h, wd] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
    let mut out = vec![0f32; n * 3 * h * wd];
    for bn in 0..n {
        for co in 0..3 {
            for i in 0..h {
                for j in 0..wd {
                    let mut acc = b[co];
                    for c in 0..ci {
                        for ki in 0..3 {
                            for kj in 0..3 {
                                let (y, xx) = (i as i64 + ki as i64 - 1, j as i64 + kj as i64 - 1);
                                if y < 0 || xx < 0 || y >= h as i64 || xx >= wd as i64 {
                                    continue;
                                }
                                let xi = ((bn * ci + c) * h + y as usize) * wd + xx as usize;
                                acc += x.data[xi] * w[((co * ci + c) * 3 + ki) * 3 + kj];
                            }
                        }
                    }
                    out[((bn * 3 + co) * h + i) * wd + j] = acc.max(0.0);
                }
            }
        }
    }
    out
}

#[test]
fn symbolic_dims_resolve_per_run_and_plans_are_cached_with_a_bound() {
    let mut rng = Rng::new(7);
    let w: Vec<f32> = (0..54).map(|_| rng.uniform() * 0.5).collect();
    let b = [0.1, -0.2, 0.05];
    let opts = SessionOptions {
        plan_cache: 2,
        ..Default::default()
    };
    let mut s = Session::from_bytes_with(&conv_model(&w, &b), &opts).expect("load");
    assert!(s.is_dynamic());
    assert_eq!(s.inputs()[0].dims, [None, Some(2), None, None]);
    assert_eq!(s.plans_cached(), 0);
    let shapes = [
        [1, 2, 8, 8],
        [2, 2, 5, 7],
        [1, 2, 8, 8],
        [3, 2, 4, 4],
        [2, 2, 5, 7],
    ];
    let mut first: Option<Vec<f32>> = None;
    for (k, shape) in shapes.iter().enumerate() {
        // Runs 0 and 2 take the same input.
        let x = if k == 0 || k == 2 {
            Tensor::new(shape.to_vec(), first_input(&mut Rng::new(100), shape)).unwrap()
        } else {
            rng.tensor(shape)
        };
        let out = s
            .run(&HashMap::from([("x".to_string(), x.clone())]))
            .expect("run");
        let y = &out["y"];
        assert_eq!(y.shape, [shape[0], 3, shape[2], shape[3]]);
        onnx_common::close(&y.data, &conv_ref(&x, &w, &b))
            .unwrap_or_else(|e| panic!("{shape:?}: {e}"));
        // The same shape again gives the same bits (a cached plan or a recompiled one).
        if k == 0 {
            first = Some(y.data.clone());
        }
        if k == 2 {
            assert_eq!(
                Some(&y.data),
                first.as_ref(),
                "a repeated shape is bit-identical"
            );
        }
        assert!(s.plans_cached() <= 2, "the LRU bound holds");
    }
    assert_eq!(s.plans_cached(), 2);
    // A static dim contradicted, and a wrong rank, name the input and the declared dims.
    let e = s
        .run(&HashMap::from([(
            "x".to_string(),
            Tensor::zeros(&[1, 3, 4, 4]),
        )]))
        .expect_err("must fail")
        .to_string();
    assert!(
        e.contains("`x`") && e.contains("[?, 2, ?, ?]") && e.contains("[1, 3, 4, 4]"),
        "{e}"
    );
}

fn first_input(rng: &mut Rng, shape: &[usize]) -> Vec<f32> {
    (0..shape.iter().product::<usize>())
        .map(|_| rng.uniform())
        .collect()
}

#[test]
fn shape_and_bound_inputs_given_at_run_time() {
    // y = Clip(Reshape(x, shape), lo, hi): the target shape and both bounds are graph inputs.
    let bytes = model(
        vec![
            node("Reshape", &["x", "shape"], &["r"], vec![]),
            node("Clip", &["r", "lo", "hi"], &["y"], vec![]),
        ],
        vec![],
        vec![
            vi("x", data_type::FLOAT, &[Some(12)]),
            vi("shape", data_type::INT64, &[Some(2)]),
            vi("lo", data_type::FLOAT, &[]),
            vi("hi", data_type::FLOAT, &[]),
        ],
    );
    let mut s = Session::from_bytes(&bytes).expect("load");
    assert!(s.is_dynamic());
    let host: Vec<bool> = s.declared_inputs().iter().map(|i| i.host).collect();
    assert_eq!(host, [false, true, true, true]);
    let x: Vec<f32> = (0..12).map(|i| i as f32 - 6.0).collect();
    let run = |s: &mut Session, shape: [i64; 2], lo: f32, hi: f32| {
        let feeds = HashMap::from([
            ("x".to_string(), HostTensor::f32(vec![12], x.clone())),
            (
                "shape".to_string(),
                HostTensor::i64(vec![2], shape.to_vec()),
            ),
            ("lo".to_string(), HostTensor::f32(vec![], vec![lo])),
            ("hi".to_string(), HostTensor::f32(vec![], vec![hi])),
        ]);
        s.run_host(&feeds).expect("run").remove("y").expect("y")
    };
    let want = |lo: f32, hi: f32| -> Vec<f32> { x.iter().map(|v| v.clamp(lo, hi)).collect() };
    let y = run(&mut s, [3, 4], -2.0, 3.0);
    assert_eq!(y.shape, [3, 4]);
    assert_eq!(y.as_f32(), want(-2.0, 3.0));
    let y = run(&mut s, [6, -1], 0.0, 1.5);
    assert_eq!(y.shape, [6, 2]);
    assert_eq!(y.as_f32(), want(0.0, 1.5));
    assert_eq!(s.plans_cached(), 2, "one plan per distinct host value");
    let y = run(&mut s, [3, 4], -2.0, 3.0);
    assert_eq!(y.as_f32(), want(-2.0, 3.0));
    assert_eq!(s.plans_cached(), 2, "a value seen before reuses its plan");
    // An input of the wrong dtype names the input and both dtypes.
    let feeds = HashMap::from([
        ("x".to_string(), HostTensor::f32(vec![12], x.clone())),
        (
            "shape".to_string(),
            HostTensor::f32(vec![2], vec![3.0, 4.0]),
        ),
        ("lo".to_string(), HostTensor::f32(vec![], vec![0.0])),
        ("hi".to_string(), HostTensor::f32(vec![], vec![1.0])),
    ]);
    let e = s.run_host(&feeds).expect_err("must fail").to_string();
    assert!(
        e.contains("`shape`") && e.contains("int64") && e.contains("float32"),
        "{e}"
    );
    assert_eq!(s.declared_inputs()[1].dtype, DType::I64);
}

#[test]
fn static_models_compile_at_load_as_before() {
    let mut rng = Rng::new(3);
    let w: Vec<f32> = (0..54).map(|_| rng.uniform() * 0.5).collect();
    let mut opts = SessionOptions::default();
    opts.import
        .input_shapes
        .insert("x".into(), vec![1, 2, 6, 6]);
    let s = Session::from_bytes_with(&conv_model(&w, &[0.0; 3]), &opts).expect("load");
    assert!(!s.is_dynamic());
    assert_eq!(s.plans_cached(), 1);
    assert_eq!(s.inputs()[0].shape, [1, 2, 6, 6]);
    assert!(s.plan().is_some());
}
