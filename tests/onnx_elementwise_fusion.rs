//! Elementwise fusion by construction (issue 17, graph::passes::fuse_elementwise): small ONNX
//! graphs built here, each activation in several exporter orders, checked for the fused form
//! (the ops left after the passes) and for the output against a reference computed in Rust from
//! the graph as written (the unfused arithmetic, f64). Also the generated kernel against its CPU
//! twin for each input layout, and the new epilogue activations on every conv kernel.

mod common;
mod onnx_common;

use std::collections::HashMap;

use bevrt::internals::ops::conv::{Conv2d, ConvKernel, Epilogue, Residual};
use bevrt::internals::ops::elementwise::{Binary, Unary};
use bevrt::internals::ops::fused_elementwise::{FusedElementwise, Operand, Step};
use bevrt::internals::ops::matmul::MatMul;
use bevrt::internals::ops::{run, Op};
use bevrt::onnx::proto::*;
use bevrt::session::{Session, SessionOptions};
use bevrt::tensor::Tensor;
use common::*;
use onnx_common::{fixed_info, model_bytes};

const F32: i32 = data_type::FLOAT;

fn node(op: &str, inputs: &[&str], output: &str) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: format!("{op}_{output}"),
        op_type: op.into(),
        ..Default::default()
    }
}

fn with_floats(mut n: NodeProto, attrs: &[(&str, f32)]) -> NodeProto {
    n.attribute = attrs
        .iter()
        .map(|(k, v)| AttributeProto {
            name: k.to_string(),
            r#type: attribute_type::FLOAT,
            f: *v,
            ..Default::default()
        })
        .collect();
    n
}

fn init(name: &str, dims: &[i64], data: Vec<f32>) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: F32,
        float_data: data,
        ..Default::default()
    }
}

/// A scalar initializer (0-D, as exporters write constants).
fn scalar(name: &str, v: f32) -> TensorProto {
    init(name, &[], vec![v])
}

/// A graph of `nodes` from inputs `ins` (name, shape) to output y of shape `out`.
fn graph(
    nodes: Vec<NodeProto>,
    inits: Vec<TensorProto>,
    ins: &[(&str, &[i64])],
    out: &[i64],
) -> Vec<u8> {
    let g = GraphProto {
        node: nodes,
        name: "g".into(),
        initializer: inits,
        input: ins.iter().map(|(n, s)| fixed_info(n, F32, s)).collect(),
        output: vec![fixed_info("y", F32, out)],
        ..Default::default()
    };
    model_bytes(g, 17)
}

/// The session's ops after the passes and its output for `inputs`.
fn load_run(bytes: &[u8], inputs: &[(&str, &Tensor)]) -> (Vec<(String, usize)>, usize, Tensor) {
    let mut s = Session::from_bytes(bytes).expect("load");
    let feed: HashMap<String, Tensor> = inputs
        .iter()
        .map(|(n, t)| (n.to_string(), (*t).clone()))
        .collect();
    let y = s.run(&feed).expect("run").remove("y").expect("y");
    let r = s.report();
    (r.ops.clone(), r.dispatches, y)
}

fn ops(list: &[(&str, usize)]) -> Vec<(String, usize)> {
    let mut v: Vec<(String, usize)> = list.iter().map(|(k, n)| (k.to_string(), *n)).collect();
    v.sort();
    v
}

fn sorted(mut v: Vec<(String, usize)>) -> Vec<(String, usize)> {
    v.sort();
    v
}

fn input(seed: u64, shape: &[usize], scale: f32) -> Tensor {
    let mut t = Rng::new(seed).tensor(shape);
    t.data.iter_mut().for_each(|v| *v *= scale);
    t
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

/// Checks each graph in `forms` fuses to `want` ops and computes `f` elementwise on x.
fn unary_forms(
    name: &str,
    forms: Vec<(Vec<NodeProto>, Vec<TensorProto>)>,
    want: &[(&str, usize)],
    f: fn(f64) -> f64,
) {
    let shape = [2usize, 3, 5, 7];
    let x = input(7, &shape, 6.0);
    let want_y: Vec<f32> = x.data.iter().map(|&v| f(v as f64) as f32).collect();
    for (k, (nodes, inits)) in forms.into_iter().enumerate() {
        let m = graph(nodes, inits, &[("x", &[2, 3, 5, 7])], &[2, 3, 5, 7]);
        let (got_ops, dispatches, y) = load_run(&m, &[("x", &x)]);
        assert_eq!(sorted(got_ops), ops(want), "{name} form {k}");
        assert_eq!(dispatches, 1, "{name} form {k}");
        onnx_common::close(&y.data, &want_y).unwrap_or_else(|e| panic!("{name} form {k}: {e}"));
    }
}

#[test]
fn silu_in_either_order_is_one_silu() {
    let forms = vec![
        (
            vec![node("Sigmoid", &["x"], "s"), node("Mul", &["x", "s"], "y")],
            vec![],
        ),
        (
            vec![node("Sigmoid", &["x"], "s"), node("Mul", &["s", "x"], "y")],
            vec![],
        ),
    ];
    unary_forms("silu", forms, &[("Silu", 1)], |v| v * sigmoid(v));
}

#[test]
fn hard_swish_forms_are_one_hard_swish() {
    let relu6 = |a: &str, out: &str| {
        vec![
            node("Max", &[a, "zero"], &format!("{out}_m")),
            node("Min", &[&format!("{out}_m"), "six"], out),
        ]
    };
    let consts = || {
        vec![
            scalar("three", 3.0),
            scalar("six", 6.0),
            scalar("zero", 0.0),
        ]
    };
    let mut clip_form = vec![node("Add", &["x", "three"], "a")];
    clip_form.push(node("Clip", &["a", "zero", "six"], "c"));
    clip_form.push(node("Mul", &["x", "c"], "m"));
    clip_form.push(node("Div", &["m", "six"], "y"));
    let mut minmax = vec![node("Add", &["three", "x"], "a")];
    minmax.extend(relu6("a", "c"));
    minmax.push(node("Div", &["c", "six"], "d"));
    minmax.push(node("Mul", &["d", "x"], "y"));
    let hs = with_floats(
        node("HardSigmoid", &["x"], "h"),
        &[("alpha", 1.0 / 6.0), ("beta", 0.5)],
    );
    let forms = vec![
        (clip_form, consts()),
        (minmax, consts()),
        (vec![hs.clone(), node("Mul", &["h", "x"], "y")], vec![]),
        (vec![hs, node("Mul", &["x", "h"], "y")], vec![]),
        (vec![node("HardSwish", &["x"], "y")], vec![]),
    ];
    unary_forms("hard-swish", forms, &[("HardSwish", 1)], |v| {
        v * (v + 3.0).clamp(0.0, 6.0) / 6.0
    });
}

#[test]
fn gelu_forms_are_one_gelu() {
    let erf_form = |order: usize| {
        let mut n = vec![
            node("Div", &["x", "sqrt2"], "d"),
            node("Erf", &["d"], "e"),
            node("Add", &["e", "one"], "a"),
        ];
        match order {
            0 => n.extend([
                node("Mul", &["x", "a"], "m"),
                node("Mul", &["m", "half"], "y"),
            ]),
            1 => n.extend([
                node("Mul", &["half", "x"], "m"),
                node("Mul", &["a", "m"], "y"),
            ]),
            _ => n.extend([
                node("Mul", &["a", "half"], "m"),
                node("Mul", &["x", "m"], "y"),
            ]),
        }
        let c = vec![
            scalar("sqrt2", std::f32::consts::SQRT_2),
            scalar("one", 1.0),
            scalar("half", 0.5),
        ];
        (n, c)
    };
    let erf_mul = (
        vec![
            node("Mul", &["x", "rsqrt2"], "d"),
            node("Erf", &["d"], "e"),
            node("Add", &["one", "e"], "a"),
            node("Mul", &["x", "half"], "m"),
            node("Mul", &["m", "a"], "y"),
        ],
        vec![
            scalar("rsqrt2", std::f32::consts::FRAC_1_SQRT_2),
            scalar("one", 1.0),
            scalar("half", 0.5),
        ],
    );
    let forms = vec![erf_form(0), erf_form(1), erf_form(2), erf_mul];
    unary_forms("gelu", forms, &[("Gelu", 1)], |v| {
        0.5 * v * (1.0 + erf(v / std::f64::consts::SQRT_2))
    });
    let tanh_form = |cube: usize| {
        let mut n = match cube {
            0 => vec![node("Pow", &["x", "three"], "p")],
            _ => vec![
                node("Mul", &["x", "x"], "p2"),
                node("Mul", &["p2", "x"], "p"),
            ],
        };
        n.extend([
            node("Mul", &["k", "p"], "kp"),
            node("Add", &["x", "kp"], "s"),
            node("Mul", &["s", "c"], "z"),
            node("Tanh", &["z"], "t"),
            node("Add", &["t", "one"], "a"),
            node("Mul", &["half", "x"], "m"),
            node("Mul", &["m", "a"], "y"),
        ]);
        let c = vec![
            scalar("three", 3.0),
            scalar("k", 0.044715),
            scalar("c", (2.0 / std::f32::consts::PI).sqrt()),
            scalar("one", 1.0),
            scalar("half", 0.5),
        ];
        (n, c)
    };
    unary_forms(
        "gelu-tanh",
        vec![tanh_form(0), tanh_form(1)],
        &[("Gelu", 1)],
        |v| {
            let c = (2.0 / std::f64::consts::PI).sqrt();
            0.5 * v * (1.0 + (c * (v + 0.044715 * v * v * v)).tanh())
        },
    );
}

/// erf in f64: the crate's series / continued fraction (~1e-15), not the shaders' A&S formula.
fn erf(x: f64) -> f64 {
    bevrt::internals::ops::elementwise::erf(x)
}

/// A squeeze-excite tail: x * hardsigmoid(s [N, C, 1, 1]) + b [C, 1, 1], then ReLU: one
/// generated kernel over three inputs of three layouts.
#[test]
fn broadcast_chain_is_one_kernel() {
    let (xs, ss) = ([2usize, 4, 5, 6], [2usize, 4, 1, 1]);
    let x = input(1, &xs, 2.0);
    let s = input(2, &ss, 3.0);
    let b: Vec<f32> = (0..4).map(|c| c as f32 * 0.25 - 0.4).collect();
    for order in 0..2 {
        let mul = if order == 0 {
            node("Mul", &["x", "h"], "m")
        } else {
            node("Mul", &["h", "x"], "m")
        };
        let nodes = vec![
            with_floats(
                node("HardSigmoid", &["s"], "h"),
                &[("alpha", 0.2), ("beta", 0.5)],
            ),
            mul,
            node("Add", &["b", "m"], "a"),
            node("Relu", &["a"], "y"),
        ];
        let m = graph(
            nodes,
            vec![init("b", &[4, 1, 1], b.clone())],
            &[("x", &[2, 4, 5, 6]), ("s", &[2, 4, 1, 1])],
            &[2, 4, 5, 6],
        );
        let (got_ops, dispatches, y) = load_run(&m, &[("x", &x), ("s", &s)]);
        assert_eq!(
            sorted(got_ops),
            ops(&[("FusedElementwise", 1)]),
            "order {order}"
        );
        assert_eq!(dispatches, 1);
        let want: Vec<f32> = (0..x.data.len())
            .map(|i| {
                let (n, c) = (i / (4 * 30), (i / 30) % 4);
                let h = (0.2 * s.data[n * 4 + c] as f64 + 0.5).clamp(0.0, 1.0);
                (x.data[i] as f64 * h + b[c] as f64).max(0.0) as f32
            })
            .collect();
        onnx_common::close(&y.data, &want).expect("broadcast chain");
    }
}

/// A value read twice inside the tree is computed twice in the one kernel (no round trip through
/// memory); one that is also a graph output stays a value, and the tree fuses around it.
#[test]
fn shared_intermediates() {
    let x = input(3, &[3, 8], 2.0);
    let nodes = vec![
        node("Sigmoid", &["x"], "s"),
        node("Exp", &["s"], "e"),
        node("Neg", &["e"], "n"),
        node("Tanh", &["s"], "t"),
        node("Abs", &["t"], "u"),
        node("Add", &["n", "u"], "y"),
    ];
    let want: Vec<f32> = x
        .data
        .iter()
        .map(|&v| {
            let s = sigmoid(v as f64);
            (-s.exp() + s.tanh().abs()) as f32
        })
        .collect();
    let m = graph(nodes, vec![], &[("x", &[3, 8])], &[3, 8]);
    let (got_ops, _, y) = load_run(&m, &[("x", &x)]);
    assert_eq!(sorted(got_ops), ops(&[("FusedElementwise", 1)]));
    onnx_common::close(&y.data, &want).expect("diamond");
    // s also a graph output
    let mut model = <ModelProto as prost::Message>::decode(m.as_slice()).expect("decode");
    let g = model.graph.as_mut().expect("graph");
    g.output.push(fixed_info("s", F32, &[3, 8]));
    let m = prost::Message::encode_to_vec(&model);
    let (got_ops, _, y) = load_run(&m, &[("x", &x)]);
    assert_eq!(
        sorted(got_ops),
        ops(&[("FusedElementwise", 1), ("Sigmoid", 1)])
    );
    onnx_common::close(&y.data, &want).expect("s an output");
}

/// A ladder of diamonds (t = t * t, 40 times) fuses in bounded steps: the subtree bound stops
/// the growth (each level would double it), the result is still exact.
#[test]
fn diamond_ladder_stays_bounded() {
    let x = input(4, &[2, 5], 1.0);
    let mut nodes = vec![node("Sigmoid", &["x"], "t0")];
    for i in 0..40 {
        let (a, b) = (format!("t{i}"), format!("t{}", i + 1));
        nodes.push(node("Mul", &[&a, &a], &b));
    }
    nodes.push(node("Neg", &["t40"], "y"));
    let m = graph(nodes, vec![], &[("x", &[2, 5])], &[2, 5]);
    let (got_ops, _, y) = load_run(&m, &[("x", &x)]);
    let fused: usize = got_ops.iter().map(|(_, n)| n).sum();
    assert!(fused < 42, "{got_ops:?}");
    let want: Vec<f32> = x
        .data
        .iter()
        .map(|&v| -(0..40).fold(sigmoid(v as f64) as f32, |t, _| t * t))
        .collect();
    onnx_common::close(&y.data, &want).expect("ladder");
}

fn conv_graph(tail: Vec<NodeProto>, extra_in: &[(&str, &[i64])]) -> Vec<u8> {
    let mut rng = Rng::new(5);
    let w: Vec<f32> = (0..6 * 4 * 9).map(|_| rng.uniform() * 0.3).collect();
    let bias: Vec<f32> = (0..6).map(|_| rng.uniform() * 0.2).collect();
    let mut conv = node("Conv", &["x", "w", "b"], "c");
    conv.attribute = vec![AttributeProto {
        name: "pads".into(),
        r#type: attribute_type::INTS,
        ints: vec![1, 1, 1, 1],
        ..Default::default()
    }];
    let mut nodes = vec![conv];
    nodes.extend(tail);
    let mut ins: Vec<(&str, &[i64])> = vec![("x", &[1, 4, 8, 8])];
    ins.extend_from_slice(extra_in);
    graph(
        nodes,
        vec![init("w", &[6, 4, 3, 3], w), init("b", &[6], bias)],
        &ins,
        &[1, 6, 8, 8],
    )
}

/// Conv -> SiLU (either order) -> Add(residual): one Conv with activation and residual; the
/// reference is the same graph with fusion off (the GPU's unfused ops, each matched against its
/// CPU twin elsewhere).
#[test]
fn conv_silu_residual_joins_the_epilogue() {
    let x = input(4, &[1, 4, 8, 8], 1.0);
    let r = input(6, &[1, 6, 8, 8], 1.0);
    let tails = [
        vec![
            node("Sigmoid", &["c"], "s"),
            node("Mul", &["c", "s"], "m"),
            node("Add", &["m", "r"], "y"),
        ],
        vec![
            node("Sigmoid", &["c"], "s"),
            node("Mul", &["s", "c"], "m"),
            node("Add", &["r", "m"], "y"),
        ],
    ];
    for (k, tail) in tails.into_iter().enumerate() {
        let m = conv_graph(tail, &[("r", &[1, 6, 8, 8])]);
        let (got_ops, _, y) = load_run(&m, &[("x", &x), ("r", &r)]);
        assert_eq!(sorted(got_ops), ops(&[("Conv+Act+Add", 1)]), "form {k}");
        let opts = SessionOptions {
            no_fuse: true,
            ..Default::default()
        };
        let mut s = Session::from_bytes_with(&m, &opts).expect("unfused");
        let feed = HashMap::from([("x".to_string(), x.clone()), ("r".to_string(), r.clone())]);
        let want = s.run(&feed).expect("run").remove("y").expect("y");
        assert_eq!(s.report().ops.len(), 4, "unfused: {:?}", s.report().ops);
        onnx_common::close(&y.data, &want.data).unwrap_or_else(|e| panic!("form {k}: {e}"));
    }
    // act(conv + r) with the hard-swish spelled out: the residual goes before the activation.
    let tail = vec![
        node("Add", &["c", "r"], "a"),
        node("Add", &["a", "three"], "a3"),
        node("Clip", &["a3", "zero", "six"], "cl"),
        node("Mul", &["a", "cl"], "m"),
        node("Div", &["m", "six"], "y"),
    ];
    let mut m = conv_graph(tail, &[("r", &[1, 6, 8, 8])]);
    let mut model = <ModelProto as prost::Message>::decode(m.as_slice()).expect("decode");
    let g = model.graph.as_mut().expect("graph");
    g.initializer.extend([
        scalar("three", 3.0),
        scalar("zero", 0.0),
        scalar("six", 6.0),
    ]);
    m = prost::Message::encode_to_vec(&model);
    let (got_ops, _, y) = load_run(&m, &[("x", &x), ("r", &r)]);
    assert_eq!(sorted(got_ops), ops(&[("Conv+Add+Act", 1)]));
    let opts = SessionOptions {
        no_fuse: true,
        ..Default::default()
    };
    let mut s = Session::from_bytes_with(&m, &opts).expect("unfused");
    let feed = HashMap::from([("x".to_string(), x.clone()), ("r".to_string(), r.clone())]);
    let want = s.run(&feed).expect("run").remove("y").expect("y");
    onnx_common::close(&y.data, &want.data).expect("conv + add + hard-swish");
}

/// MatMul -> Add(bias) -> x * sigmoid(x): MatMul with bias and a Silu epilogue.
#[test]
fn matmul_silu_joins_the_epilogue() {
    let a = input(8, &[5, 12], 1.0);
    let w: Vec<f32> = {
        let mut rng = Rng::new(9);
        (0..12 * 8).map(|_| rng.uniform() * 0.5).collect()
    };
    let bias: Vec<f32> = (0..8).map(|i| i as f32 * 0.1 - 0.3).collect();
    let nodes = vec![
        node("MatMul", &["a", "w"], "p"),
        node("Add", &["p", "bias"], "q"),
        node("Sigmoid", &["q"], "s"),
        node("Mul", &["s", "q"], "y"),
    ];
    let m = graph(
        nodes,
        vec![
            init("w", &[12, 8], w.clone()),
            init("bias", &[8], bias.clone()),
        ],
        &[("a", &[5, 12])],
        &[5, 8],
    );
    let (got_ops, dispatches, y) = load_run(&m, &[("a", &a)]);
    assert_eq!(sorted(got_ops), ops(&[("MatMul", 1)]));
    assert_eq!(dispatches, 1);
    let want: Vec<f32> = affine_ref(&a.data, &w, &bias, 12)
        .into_iter()
        .map(|q| (q * sigmoid(q)) as f32)
        .collect();
    onnx_common::close(&y.data, &want).expect("matmul silu");
}

/// a [rows, k] @ w [k, n] + bias [n] in f64, row-major (n = bias.len()).
fn affine_ref(a: &[f32], w: &[f32], bias: &[f32], k: usize) -> Vec<f64> {
    let n = bias.len();
    (0..a.len() / k * n)
        .map(|i| {
            let (r, c) = (i / n, i % n);
            let dot: f64 = (0..k)
                .map(|j| a[r * k + j] as f64 * w[j * n + c] as f64)
                .sum();
            dot + bias[c] as f64
        })
        .collect()
}

/// MatMul -> Add(bias) -> exact GELU as torch exports it (Div by sqrt 2, Erf, Add 1, Mul x,
/// Mul 0.5): one MatMul with bias and a Gelu epilogue (transformer MLPs' fc1).
#[test]
fn matmul_gelu_joins_the_epilogue() {
    let a = input(10, &[7, 12], 2.0);
    let w: Vec<f32> = {
        let mut rng = Rng::new(10);
        (0..12 * 8).map(|_| rng.uniform() * 0.5).collect()
    };
    let bias: Vec<f32> = (0..8).map(|i| i as f32 * 0.2 - 0.7).collect();
    let nodes = vec![
        node("MatMul", &["a", "w"], "p"),
        node("Add", &["p", "bias"], "q"),
        node("Div", &["q", "sqrt2"], "d"),
        node("Erf", &["d"], "e"),
        node("Add", &["e", "one"], "f"),
        node("Mul", &["q", "f"], "g"),
        node("Mul", &["g", "half"], "y"),
    ];
    let m = graph(
        nodes,
        vec![
            init("w", &[12, 8], w.clone()),
            init("bias", &[8], bias.clone()),
            scalar("sqrt2", std::f32::consts::SQRT_2),
            scalar("one", 1.0),
            scalar("half", 0.5),
        ],
        &[("a", &[7, 12])],
        &[7, 8],
    );
    let (got_ops, dispatches, y) = load_run(&m, &[("a", &a)]);
    assert_eq!(sorted(got_ops), ops(&[("MatMul", 1)]));
    assert_eq!(dispatches, 1);
    let want: Vec<f32> = affine_ref(&a.data, &w, &bias, 12)
        .into_iter()
        .map(|q| (0.5 * q * (1.0 + erf(q / std::f64::consts::SQRT_2))) as f32)
        .collect();
    onnx_common::close(&y.data, &want).expect("matmul gelu");
}

/// A transformer block's residuals as exported: h = x + (x W1 + b1), y = h + relu(h W2 + b2),
/// and a Gemm's y = x + (x W^T + c): each add joins its product's epilogue (h, read twice,
/// stays one value; the second MatMul adds it after the activation).
#[test]
fn residual_adds_join_matmul_and_gemm_epilogues() {
    let x = input(12, &[2, 6, 8], 1.0);
    let mut rng = Rng::new(13);
    let w1: Vec<f32> = (0..64).map(|_| rng.uniform() * 0.5).collect();
    let w2: Vec<f32> = (0..64).map(|_| rng.uniform() * 0.5).collect();
    let b1: Vec<f32> = (0..8).map(|i| i as f32 * 0.1 - 0.4).collect();
    let b2: Vec<f32> = (0..8).map(|i| 0.3 - i as f32 * 0.05).collect();
    let nodes = vec![
        node("MatMul", &["x", "w1"], "p1"),
        node("Add", &["b1", "p1"], "q1"),
        node("Add", &["x", "q1"], "h"),
        node("MatMul", &["h", "w2"], "p2"),
        node("Add", &["p2", "b2"], "q2"),
        node("Relu", &["q2"], "r2"),
        node("Add", &["h", "r2"], "y"),
    ];
    let m = graph(
        nodes,
        vec![
            init("w1", &[8, 8], w1.clone()),
            init("w2", &[8, 8], w2.clone()),
            init("b1", &[8], b1.clone()),
            init("b2", &[8], b2.clone()),
        ],
        &[("x", &[2, 6, 8])],
        &[2, 6, 8],
    );
    let (got_ops, dispatches, y) = load_run(&m, &[("x", &x)]);
    assert_eq!(sorted(got_ops), ops(&[("MatMul", 2)]));
    assert_eq!(dispatches, 2);
    let h: Vec<f32> = affine_ref(&x.data, &w1, &b1, 8)
        .iter()
        .zip(&x.data)
        .map(|(q, x)| (q + *x as f64) as f32)
        .collect();
    let want: Vec<f32> = affine_ref(&h, &w2, &b2, 8)
        .iter()
        .zip(&h)
        .map(|(q, h)| (q.max(0.0) + *h as f64) as f32)
        .collect();
    onnx_common::close(&y.data, &want).expect("matmul residuals");

    // Gemm(transB) + residual: W^T given as [n, k].
    let a = input(14, &[5, 8], 1.0);
    let wt: Vec<f32> = (0..64)
        .map(|i| ((i * 7) % 11) as f32 * 0.05 - 0.25)
        .collect();
    let mut gemm = node("Gemm", &["a", "wt", "b1"], "g");
    gemm.attribute.push(AttributeProto {
        name: "transB".into(),
        r#type: 2,
        i: 1,
        ..Default::default()
    });
    let m = graph(
        vec![gemm, node("Add", &["g", "a"], "y")],
        vec![
            init("wt", &[8, 8], wt.clone()),
            init("b1", &[8], b1.clone()),
        ],
        &[("a", &[5, 8])],
        &[5, 8],
    );
    let (got_ops, dispatches, y) = load_run(&m, &[("a", &a)]);
    assert_eq!(sorted(got_ops), ops(&[("Gemm", 1)]));
    assert_eq!(dispatches, 1);
    let w: Vec<f32> = (0..64).map(|i| wt[(i % 8) * 8 + i / 8]).collect();
    let want: Vec<f32> = affine_ref(&a.data, &w, &b1, 8)
        .iter()
        .zip(&a.data)
        .map(|(q, a)| (q + *a as f64) as f32)
        .collect();
    onnx_common::close(&y.data, &want).expect("gemm residual");
}

/// The generated kernel against its CPU twin: full, scalar and broadcast inputs, last axes that
/// do and do not divide into runs, constants (infinite bounds included) and every step kind.
#[test]
fn generated_kernel_matches_cpu_twin() {
    let ctx = ctx();
    let program = FusedElementwise {
        inputs: 4,
        steps: vec![
            Step::Binary(Binary::Sub, Operand::Input(0), Operand::Input(1)),
            Step::Binary(Binary::Div, Operand::Step(0), Operand::Input(2)),
            Step::Unary(Unary::Silu, Operand::Step(1)),
            Step::Binary(Binary::Mul, Operand::Step(2), Operand::Input(3)),
            Step::Unary(
                Unary::Clip {
                    min: f32::NEG_INFINITY,
                    max: 0.75,
                },
                Operand::Step(3),
            ),
            Step::Binary(Binary::Pow, Operand::Step(4), Operand::Const(2.0)),
            Step::Unary(Unary::Erf, Operand::Step(5)),
            Step::Binary(Binary::Max, Operand::Const(-0.25), Operand::Step(6)),
            Step::Unary(
                Unary::HardSigmoid {
                    alpha: 0.3,
                    beta: 0.4,
                },
                Operand::Step(2),
            ),
            Step::Binary(Binary::Add, Operand::Step(7), Operand::Step(8)),
        ],
    };
    let mut rng = Rng::new(11);
    for (out, shapes) in [
        (
            vec![2, 3, 4, 16],
            vec![
                vec![2, 3, 4, 16],
                vec![1, 3, 1, 1],
                vec![1],
                vec![2, 1, 4, 16],
            ],
        ),
        (
            vec![3, 5, 7],
            vec![vec![3, 5, 7], vec![5, 1], vec![3, 5, 7], vec![7]],
        ),
        (vec![9], vec![vec![1], vec![9], vec![1], vec![9]]),
    ] {
        let ts: Vec<Tensor> = shapes
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let mut t = rng.tensor(s);
                if k == 2 {
                    t.data.iter_mut().for_each(|v| *v = 0.5 + v.abs()); // a divisor
                }
                t
            })
            .collect();
        let gs: Vec<_> = ts.iter().map(|t| ctx.upload(t).unwrap()).collect();
        let refs: Vec<_> = gs.iter().collect();
        let got = ctx
            .download(&run(&ctx, &program, &refs).unwrap()[0])
            .unwrap();
        let trefs: Vec<&Tensor> = ts.iter().collect();
        let want = &program.cpu(&trefs).unwrap()[0];
        assert_eq!(got.shape, out);
        assert_eq!(want.shape, out);
        assert_close(&format!("{out:?}"), &got.data, &want.data, 1e-5);
    }
}

/// The epilogue activations on every conv kernel (and the matmul's) against the CPU twin.
#[test]
fn new_epilogue_activations_on_every_kernel() {
    let ctx = ctx();
    let acts = [
        Unary::Sigmoid,
        Unary::Tanh,
        Unary::HardSigmoid {
            alpha: 0.2,
            beta: 0.5,
        },
        Unary::HardSwish,
        Unary::Silu,
        Unary::Gelu,
        Unary::GeluTanh,
    ];
    let mut rng = Rng::new(12);
    // 3x3 on vec4 rows (k3 / row8 / tiled / direct), and a depthwise conv (grouped).
    let cases = [
        ([1usize, 4, 8, 16], [8usize, 4, 3, 3], 1usize),
        ([1, 8, 6, 8], [8, 1, 3, 3], 8),
    ];
    for (xs, ws, groups) in cases {
        let x = rng.tensor(&xs);
        let w = rng.tensor(&ws);
        let b = rng.tensor(&[ws[0]]);
        let r = rng.tensor(&[xs[0], ws[0], xs[2], xs[3]]);
        let (gx, gw, gb, gr) = (
            ctx.upload(&x).unwrap(),
            ctx.upload(&w).unwrap(),
            ctx.upload(&b).unwrap(),
            ctx.upload(&r).unwrap(),
        );
        let kernels: &[Option<ConvKernel>] = if groups == 1 {
            &[
                Some(ConvKernel::Direct),
                Some(ConvKernel::Tiled),
                Some(ConvKernel::Row8),
                None,
            ]
        } else {
            &[Some(ConvKernel::Direct), None]
        };
        for act in acts {
            for res in [None, Some(Residual::AfterActivation)] {
                for &kernel in kernels {
                    let op = Conv2d {
                        pads: [1, 1, 1, 1],
                        groups,
                        bias: true,
                        epilogue: Epilogue {
                            activation: Some(act),
                            residual: res,
                        },
                        kernel,
                        ..Default::default()
                    };
                    let mut ins = vec![&gx, &gw, &gb];
                    let mut tins = vec![&x, &w, &b];
                    if res.is_some() {
                        ins.push(&gr);
                        tins.push(&r);
                    }
                    let got = ctx.download(&run(&ctx, &op, &ins).unwrap()[0]).unwrap();
                    let want = &op.cpu(&tins).unwrap()[0];
                    assert_close(
                        &format!("{act:?} {res:?} {kernel:?} {xs:?}"),
                        &got.data,
                        &want.data,
                        1e-4,
                    );
                }
            }
        }
    }
    let (a, bm) = (rng.tensor(&[6, 16]), rng.tensor(&[16, 12]));
    let (ga, gbm) = (ctx.upload(&a).unwrap(), ctx.upload(&bm).unwrap());
    for act in acts {
        let op = MatMul {
            bias: false,
            epilogue: Epilogue::act(act),
            ..Default::default()
        };
        let got = ctx
            .download(&run(&ctx, &op, &[&ga, &gbm]).unwrap()[0])
            .unwrap();
        let want = &op.cpu(&[&a, &bm]).unwrap()[0];
        assert_close(&format!("matmul {act:?}"), &got.data, &want.data, 1e-4);
    }
}
