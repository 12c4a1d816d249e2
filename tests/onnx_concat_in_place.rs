//! Concats written in place (graph::plan `concats_in_place`, issue 17): where a Concat's inputs
//! are contiguous blocks of its output, their producers (or the host's upload, for graph
//! inputs) write straight into its buffer and the Concat runs no dispatch. Small ONNX graphs
//! built here: which Concats the memory plan places (`plan_on_host`), and every output against
//! the arithmetic computed in Rust, placed or not.

mod common;
mod onnx_common;

use std::collections::HashMap;

use bevrt::onnx::proto::*;
use bevrt::session::{plan_on_host, Session, SessionOptions};
use bevrt::tensor::Tensor;
use common::*;
use onnx_common::{close, fixed_info, model_bytes};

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

fn concat(inputs: &[&str], output: &str, axis: i64) -> NodeProto {
    let mut n = node("Concat", inputs, output);
    n.attribute = vec![AttributeProto {
        name: "axis".into(),
        r#type: attribute_type::INT,
        i: axis,
        ..Default::default()
    }];
    n
}

fn scalar(name: &str, v: f32) -> TensorProto {
    TensorProto {
        name: name.into(),
        data_type: F32,
        float_data: vec![v],
        ..Default::default()
    }
}

/// A model of `nodes` from inputs `ins` to outputs `outs` (name, shape), with the scalars
/// one = 1, two = 2 and five = 5.
fn model(nodes: Vec<NodeProto>, ins: &[(&str, &[i64])], outs: &[(&str, &[i64])]) -> Vec<u8> {
    let g = GraphProto {
        node: nodes,
        name: "g".into(),
        initializer: vec![scalar("one", 1.0), scalar("two", 2.0), scalar("five", 5.0)],
        input: ins.iter().map(|(n, s)| fixed_info(n, F32, s)).collect(),
        output: outs.iter().map(|(n, s)| fixed_info(n, F32, s)).collect(),
        ..Default::default()
    };
    model_bytes(g, 17)
}

/// Names of the Concat nodes the memory plan writes in place.
fn placed(bytes: &[u8]) -> Vec<String> {
    let plan = plan_on_host(bytes, "test", &SessionOptions::default()).expect("plan");
    plan.memory
        .in_place
        .iter()
        .map(|&i| plan.graph.nodes[i].name.clone())
        .collect()
}

fn run(bytes: &[u8], feed: &[(&str, &Tensor)]) -> HashMap<String, Tensor> {
    let mut s = Session::from_bytes(bytes).expect("load");
    let feed: HashMap<String, Tensor> = feed
        .iter()
        .map(|(n, t)| (n.to_string(), (*t).clone()))
        .collect();
    s.run(&feed).expect("run")
}

/// The channel concat of N = 1 tensors in Rust: [a channels..., b channels...].
fn cat(parts: &[&[f32]]) -> Vec<f32> {
    parts.iter().flat_map(|p| p.iter().copied()).collect()
}

fn map(x: &[f32], f: impl Fn(f32) -> f32) -> Vec<f32> {
    x.iter().map(|&v| f(v)).collect()
}

fn check(what: &str, got: &Tensor, want: &[f32]) {
    close(&got.data, want).unwrap_or_else(|e| panic!("{what}: {e}"));
}

#[test]
fn channel_concat_of_computed_tensors_is_written_in_place() {
    // p = Relu(a), q = b * 2 written into c = Concat(p, q) (axis 1, N = 1; 128 and 192
    // elements: offsets 0 and 128); p is also read after the concat. And the chained case:
    // c2 = Concat(c, r) places c (with its parts) into c2's buffer.
    let (sa, sb): (&[i64], &[i64]) = (&[1, 2, 4, 16], &[1, 3, 4, 16]);
    let bytes = model(
        vec![
            node("Relu", &["a"], "p"),
            node("Mul", &["b", "two"], "q"),
            concat(&["p", "q"], "c", 1),
            node("Mul", &["b", "five"], "r"),
            concat(&["c", "r"], "c2", -3),
            node("Add", &["c2", "one"], "y"),
            node("Mul", &["p", "five"], "z"),
        ],
        &[("a", sa), ("b", sb)],
        &[("y", &[1, 8, 4, 16]), ("z", sa)],
    );
    assert_eq!(placed(&bytes), ["Concat_c", "Concat_c2"]);
    let mut rng = Rng::new(70);
    let (a, b) = (rng.tensor(&[1, 2, 4, 16]), rng.tensor(&[1, 3, 4, 16]));
    let out = run(&bytes, &[("a", &a), ("b", &b)]);
    let p = map(&a.data, |v| v.max(0.0));
    let want = map(
        &cat(&[&p, &map(&b.data, |v| v * 2.0), &map(&b.data, |v| v * 5.0)]),
        |v| v + 1.0,
    );
    check("y", &out["y"], &want);
    check("z", &out["z"], &map(&p, |v| v * 5.0));
}

#[test]
fn batch_concat_of_graph_inputs_takes_the_uploads_in_place() {
    // The cameras of a multi-camera model: four graph inputs concatenated on the batch axis
    // are uploaded straight into the batch.
    let s: &[i64] = &[1, 2, 4, 16];
    let bytes = model(
        vec![
            concat(&["f", "r", "l", "t"], "c", 0),
            node("Mul", &["c", "five"], "y"),
        ],
        &[("f", s), ("r", s), ("l", s), ("t", s)],
        &[("y", &[4, 2, 4, 16])],
    );
    assert_eq!(placed(&bytes), ["Concat_c"]);
    let mut rng = Rng::new(71);
    let cams: Vec<Tensor> = (0..4).map(|_| rng.tensor(&[1, 2, 4, 16])).collect();
    let out = run(
        &bytes,
        &[
            ("f", &cams[0]),
            ("r", &cams[1]),
            ("l", &cams[2]),
            ("t", &cams[3]),
        ],
    );
    let parts: Vec<&[f32]> = cams.iter().map(|t| t.data.as_slice()).collect();
    check("y", &out["y"], &map(&cat(&parts), |v| v * 5.0));
}

#[test]
fn concats_that_cannot_be_placed_still_copy() {
    // Each stays a Concat dispatch, and its output is right: a dense block's concat(x, f(x))
    // (f reads the buffer it would write), the same tensor twice, channels of a batch of 2 (not
    // contiguous blocks), an offset off the 256-byte alignment (3 elements), a part that is a
    // graph output.
    let mut rng = Rng::new(72);
    let s: &[i64] = &[1, 2, 4, 16];
    let a = rng.tensor(&[1, 2, 4, 16]);
    let x = map(&a.data, |v| v + 1.0);
    let fx = map(&x, |v| v.max(0.0));

    let dense = model(
        vec![
            node("Add", &["a", "one"], "x"),
            node("Relu", &["x"], "fx"),
            concat(&["x", "fx"], "y", 1),
        ],
        &[("a", s)],
        &[("y", &[1, 4, 4, 16])],
    );
    assert!(placed(&dense).is_empty());
    check("dense", &run(&dense, &[("a", &a)])["y"], &cat(&[&x, &fx]));

    let twice = model(
        vec![node("Add", &["a", "one"], "x"), concat(&["x", "x"], "y", 1)],
        &[("a", s)],
        &[("y", &[1, 4, 4, 16])],
    );
    assert!(placed(&twice).is_empty());
    check("twice", &run(&twice, &[("a", &a)])["y"], &cat(&[&x, &x]));

    let b2 = rng.tensor(&[2, 2, 4, 16]);
    let batch2 = model(
        vec![
            node("Add", &["a", "one"], "p"),
            node("Mul", &["a", "two"], "q"),
            concat(&["p", "q"], "y", 1),
        ],
        &[("a", &[2, 2, 4, 16])],
        &[("y", &[2, 4, 4, 16])],
    );
    assert!(placed(&batch2).is_empty());
    let (p, q) = (map(&b2.data, |v| v + 1.0), map(&b2.data, |v| v * 2.0));
    let want: Vec<f32> = (0..2)
        .flat_map(|n| cat(&[&p[n * 128..][..128], &q[n * 128..][..128]]))
        .collect();
    check("batch of 2", &run(&batch2, &[("a", &b2)])["y"], &want);

    let small = rng.tensor(&[1, 1, 1, 3]);
    let unaligned = model(
        vec![
            node("Add", &["a", "one"], "p"),
            node("Mul", &["a", "two"], "q"),
            concat(&["p", "q"], "y", 1),
        ],
        &[("a", &[1, 1, 1, 3])],
        &[("y", &[1, 2, 1, 3])],
    );
    assert!(placed(&unaligned).is_empty());
    let want = cat(&[
        &map(&small.data, |v| v + 1.0),
        &map(&small.data, |v| v * 2.0),
    ]);
    check("unaligned", &run(&unaligned, &[("a", &small)])["y"], &want);

    let output_part = model(
        vec![
            node("Add", &["a", "one"], "p"),
            node("Mul", &["a", "two"], "q"),
            concat(&["p", "q"], "y", 1),
        ],
        &[("a", s)],
        &[("y", &[1, 4, 4, 16]), ("p", s)],
    );
    assert!(placed(&output_part).is_empty());
    let out = run(&output_part, &[("a", &a)]);
    let q = map(&a.data, |v| v * 2.0);
    check("output part y", &out["y"], &cat(&[&x, &q]));
    check("output part p", &out["p"], &x);
}
