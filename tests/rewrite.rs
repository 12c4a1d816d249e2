//! The rewriter the fusions run on (src/graph/rewrite.rs): on a long hand-built chain every
//! rule fires where it should, the node order stays topological, nodes left without readers
//! are removed, values read twice are not fused away, and a rewrite is a fixed point.

use bevrt::internals::graph::ir::{Binary, DType, Graph, Node, Op, Unary, ValueId};
use bevrt::internals::graph::passes::fuse;
use bevrt::internals::ops::conv::{ConvNode, Epilogue, Residual};
use bevrt::internals::ops::window::{AutoPad, Window};
use bevrt::HostTensor;

fn value(g: &mut Graph, name: &str, shape: &[usize]) -> ValueId {
    let v = g.add_value(name, DType::F32);
    g.values[v].shape = shape.to_vec();
    g.values[v].known = true;
    v
}

fn node(g: &mut Graph, name: &str, op: Op, inputs: &[ValueId], out_shape: &[usize]) -> ValueId {
    let y = value(g, &format!("{name}.y"), out_shape);
    g.nodes.push(Node {
        name: name.into(),
        op,
        inputs: inputs.iter().map(|&v| Some(v)).collect(),
        outputs: vec![y],
    });
    y
}

fn conv() -> Op {
    Op::Conv(ConvNode {
        w: Window {
            kernel_shape: vec![3, 3],
            strides: vec![1, 1],
            pads: vec![1, 1, 1, 1],
            dilations: vec![1, 1],
            auto_pad: AutoPad::NotSet,
        },
        group: 1,
        epilogue: Epilogue::none(),
    })
}

/// `blocks` residual blocks: y = relu(conv(x) + x), then a conv whose output is also read by a
/// side Relu (so that conv must keep its own output) and a dead Sigmoid branch.
fn chain(blocks: usize) -> Graph {
    let s = [1, 4, 8, 8];
    let mut g = Graph::default();
    let mut x = value(&mut g, "x", &s);
    g.inputs.push(x);
    let w = g.add_const("w", HostTensor::f32(vec![4, 4, 3, 3], vec![0.1; 144]));
    for b in 0..blocks {
        let c = node(&mut g, &format!("conv{b}"), conv(), &[x, w], &s);
        let a = node(
            &mut g,
            &format!("add{b}"),
            Op::Binary(Binary::Add),
            &[c, x],
            &s,
        );
        x = node(
            &mut g,
            &format!("relu{b}"),
            Op::Unary(Unary::Relu),
            &[a],
            &s,
        );
    }
    let shared = node(&mut g, "shared", conv(), &[x, w], &s);
    let side = node(&mut g, "side", Op::Unary(Unary::Relu), &[shared], &s);
    let other = node(&mut g, "other", Op::Unary(Unary::Tanh), &[shared], &s);
    node(&mut g, "dead", Op::Unary(Unary::Sigmoid), &[other], &s);
    g.outputs = vec![side, other];
    g.output_names = vec!["side".into(), "other".into()];
    g
}

fn is_topological(g: &Graph) -> bool {
    let mut known: Vec<bool> = vec![false; g.values.len()];
    for &i in &g.inputs {
        known[i] = true;
    }
    for (v, val) in g.values.iter().enumerate() {
        if val.konst.is_some() {
            known[v] = true;
        }
    }
    g.nodes.iter().all(|n| {
        let ok = n.inputs.iter().flatten().all(|&v| known[v]);
        for &o in &n.outputs {
            known[o] = true;
        }
        ok
    })
}

#[test]
fn long_chain_fuses_in_order_and_removes_dead_nodes() {
    let blocks = 2000;
    let mut g = chain(blocks);
    assert!(is_topological(&g));
    let st = fuse::run(&mut g);
    assert_eq!(st.conv_residual, blocks, "{st:?}");
    assert_eq!(st.conv_activation, blocks, "{st:?}");
    assert!(is_topological(&g), "the fused order is not topological");
    // Each block is one Conv+Add+Act; the shared conv is read twice and stays plain, the
    // two readers stay; the dead Sigmoid is not removed by fusion (its output is unread but it
    // was never matched), which dead-node removal handles.
    let kinds: Vec<&str> = g.nodes.iter().map(|n| n.op.kind()).collect();
    assert_eq!(
        kinds.iter().filter(|k| **k == "Conv+Add+Act").count(),
        blocks
    );
    assert_eq!(&kinds[blocks..], ["Conv", "Relu", "Tanh", "Sigmoid"]);
    for n in &g.nodes[..blocks] {
        let Op::Conv(c) = &n.op else {
            panic!("{}", n.name)
        };
        assert_eq!(c.epilogue.residual, Some(Residual::BeforeActivation));
        assert_eq!(c.epilogue.activation, Some(Unary::Relu));
        assert_eq!(n.inputs.len(), 4, "x, w, no bias, residual");
    }
    // The public output names still point at the values the readers produce.
    assert_eq!(g.output_names, ["side", "other"]);
    // A fixed point: a second rewrite changes nothing.
    let before: Vec<String> = g.nodes.iter().map(|n| format!("{:?}", n.op)).collect();
    let st = fuse::run(&mut g);
    assert_eq!(st.conv_residual + st.conv_activation, 0, "{st:?}");
    let after: Vec<String> = g.nodes.iter().map(|n| format!("{:?}", n.op)).collect();
    assert_eq!(before, after);
}

#[test]
fn matched_nodes_without_other_readers_are_removed() {
    // conv -> relu where the conv's output is a graph output too: no fusion, nothing removed.
    let s = [1, 4, 8, 8];
    let mut g = Graph::default();
    let x = value(&mut g, "x", &s);
    g.inputs.push(x);
    let w = g.add_const("w", HostTensor::f32(vec![4, 4, 3, 3], vec![0.1; 144]));
    let c = node(&mut g, "conv", conv(), &[x, w], &s);
    let r = node(&mut g, "relu", Op::Unary(Unary::Relu), &[c], &s);
    g.outputs = vec![c, r];
    g.output_names = vec!["c".into(), "r".into()];
    let st = fuse::run(&mut g);
    assert_eq!(st.conv_activation, 0);
    assert_eq!(g.nodes.len(), 2);
    // Without the extra output, the relu's slot holds the fused conv and the conv is gone.
    g.outputs = vec![r];
    g.output_names = vec!["r".into()];
    let st = fuse::run(&mut g);
    assert_eq!(st.conv_activation, 1);
    assert_eq!(g.nodes.len(), 1);
    assert_eq!(g.nodes[0].name, "relu");
    assert_eq!(g.nodes[0].op.kind(), "Conv+Act");
    assert_eq!(g.nodes[0].outputs, vec![r]);
}
