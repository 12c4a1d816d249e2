//! The reductions (every ReduceKind), CumSum, GroupNorm / InstanceNorm and LpNorm on the GPU
//! against their CPU twins on random data, analytic checks of the twins, and load errors for
//! bad attributes naming node and op.
mod common;
mod onnx_common;

use bevrt::internals::ops::cumsum::CumSum;
use bevrt::internals::ops::group_norm::GroupNorm;
use bevrt::internals::ops::lp_norm::LpNorm;
use bevrt::internals::ops::reduce::{Reduce, ReduceKind};
use bevrt::internals::ops::{run, Op};
use bevrt::onnx::proto::*;
use bevrt::session::Session;
use bevrt::tensor::Tensor;
use common::*;
use onnx_common::{int_attr, ints_attr};

const SHAPES: [&[usize]; 8] = [
    &[1],
    &[7, 13],
    &[2, 3, 5, 9],
    &[1, 1, 1, 1],
    &[3, 1, 17, 4],
    &[2, 6, 31, 33],
    // whole vec4s along a reduced row or across the rows: reduce.wgsl's vec4 entries
    &[2, 8, 12],
    &[5, 3, 8],
];

fn gpu(op: &dyn Op, x: &[&Tensor]) -> Tensor {
    let ctx = ctx();
    let g: Vec<_> = x.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let refs: Vec<_> = g.iter().collect();
    ctx.download(&run(&ctx, op, &refs).unwrap()[0]).unwrap()
}

/// Every non-empty subset of the axes of a rank-r tensor (r <= 4).
fn subsets(r: usize) -> Vec<Vec<usize>> {
    (1..1usize << r)
        .map(|m| (0..r).filter(|a| m >> a & 1 == 1).collect())
        .collect()
}

#[test]
fn every_reduction_matches_cpu_twin_over_every_axis_set() {
    let mut rng = Rng::new(31);
    for shape in SHAPES {
        let x = rng.tensor(shape);
        let shifted = |k: f32| {
            let mut t = x.clone();
            for v in &mut t.data {
                *v = 1.0 + *v * k;
            }
            t
        };
        // The sums on values of one sign (a signed sum of 10^4 values can cancel to far
        // below its f32 rounding error, which the max-|ref| tolerance cannot judge); the
        // product and the log of the sum close to 1 (keeps a product of 10^4 values in range);
        // max, min and log-sum-exp on the signed values.
        let (sums, near_one) = (shifted(0.5), shifted(0.01));
        for kind in ReduceKind::ALL {
            let input = match kind {
                ReduceKind::Prod | ReduceKind::LogSum => &near_one,
                ReduceKind::Max | ReduceKind::Min | ReduceKind::LogSumExp => &x,
                _ => &sums,
            };
            for axes in subsets(shape.len()) {
                for keepdims in [true, false] {
                    let op = Reduce {
                        kind,
                        axes: axes.clone(),
                        keepdims,
                    };
                    let want = &op.cpu(&[input]).unwrap()[0];
                    let got = gpu(&op, &[input]);
                    assert_eq!(got.shape, want.shape, "{op:?} {shape:?}");
                    assert_close(&format!("{op:?} {shape:?}"), &got.data, &want.data, 1e-4);
                }
            }
        }
    }
}

#[test]
fn reduction_twins_give_the_textbook_values() {
    let x = Tensor::new(vec![2, 3], vec![1.0, -2.0, 3.0, 0.5, 4.0, -1.0]).unwrap();
    let row = |kind, want: [f32; 2]| {
        let op = Reduce {
            kind,
            axes: vec![1],
            keepdims: false,
        };
        let y = &op.cpu(&[&x]).unwrap()[0];
        assert_eq!(y.shape, vec![2]);
        assert_close(&format!("{kind:?}"), &y.data, &want, 1e-6);
        // and the GPU agrees
        assert_close(&format!("{kind:?} gpu"), &gpu(&op, &[&x]).data, &want, 1e-5);
    };
    row(ReduceKind::Sum, [2.0, 3.5]);
    row(ReduceKind::Mean, [2.0 / 3.0, 3.5 / 3.0]);
    row(ReduceKind::SumSquare, [14.0, 17.25]);
    row(ReduceKind::L1, [6.0, 5.5]);
    row(ReduceKind::L2, [14f32.sqrt(), 17.25f32.sqrt()]);
    row(ReduceKind::Max, [3.0, 4.0]);
    row(ReduceKind::Min, [-2.0, -1.0]);
    row(ReduceKind::Prod, [-6.0, -2.0]);
    row(
        ReduceKind::LogSumExp,
        [
            (1f32.exp() + (-2f32).exp() + 3f32.exp()).ln(),
            (0.5f32.exp() + 4f32.exp() + (-1f32).exp()).ln(),
        ],
    );
    // log-sum-exp of large values stays finite (the maximum is subtracted first)
    let big = Tensor::new(vec![1, 2], vec![100.0, 100.0]).unwrap();
    let op = Reduce {
        kind: ReduceKind::LogSumExp,
        axes: vec![1],
        keepdims: true,
    };
    let want = [100.0 + 2f32.ln()];
    assert_close("lse big", &gpu(&op, &[&big]).data, &want, 1e-6);
    // every element is visited once: summing ones over all axes counts them exactly (the
    // division-based index walk this kernel had dropped the last element of [4, 4096])
    for shape in [
        &[4usize, 4096][..],
        &[2, 6, 31, 33],
        &[3, 1, 17, 4],
        &[64, 4, 64],
    ] {
        let n: usize = shape.iter().product();
        let ones = Tensor::new(shape.to_vec(), vec![1.0; n]).unwrap();
        let op = Reduce {
            kind: ReduceKind::Sum,
            axes: (0..shape.len()).collect(),
            keepdims: false,
        };
        assert_eq!(gpu(&op, &[&ones]).data, [n as f32], "{shape:?}");
    }
    // zero-sized inputs are a shape error naming the op, not a panic
    let e = op.output_shapes(&[&[2, 0]]).unwrap_err().to_string();
    assert!(
        e.contains("ReduceLogSumExp") && e.contains("zero-sized"),
        "{e}"
    );
}

#[test]
fn cumsum_matches_cpu_twin_on_every_axis_and_mode() {
    let mut rng = Rng::new(32);
    for shape in SHAPES {
        let x = rng.tensor(shape);
        let r = shape.len() as i64;
        for axis in -r..r {
            for exclusive in [false, true] {
                for reverse in [false, true] {
                    let op = CumSum {
                        axis,
                        exclusive,
                        reverse,
                    };
                    let want = &op.cpu(&[&x]).unwrap()[0];
                    let got = gpu(&op, &[&x]);
                    assert_close(&format!("{op:?} {shape:?}"), &got.data, &want.data, 1e-4);
                }
            }
        }
    }
    let x = Tensor::new(vec![4], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
    for (exclusive, reverse, want) in [
        (false, false, [1.0, 3.0, 6.0, 10.0]),
        (true, false, [0.0, 1.0, 3.0, 6.0]),
        (false, true, [10.0, 9.0, 7.0, 4.0]),
        (true, true, [9.0, 7.0, 4.0, 0.0]),
    ] {
        let op = CumSum {
            axis: 0,
            exclusive,
            reverse,
        };
        assert_eq!(op.cpu(&[&x]).unwrap()[0].data, want, "{op:?}");
        assert_eq!(gpu(&op, &[&x]).data, want, "{op:?} gpu");
    }
}

#[test]
fn group_and_instance_norm_match_cpu_twin() {
    let mut rng = Rng::new(33);
    let shapes: [&[usize]; 8] = [
        &[2, 6],
        &[1, 4, 5, 7],
        &[2, 6, 31, 33],
        &[3, 8, 17],
        &[1, 12, 1, 1],
        // whole vec4s per channel: the vec4 entries, runs of 2, 4 and 1 vec4s
        &[2, 6, 4, 6],
        &[1, 8, 16, 16],
        &[2, 4, 4],
    ];
    for shape in shapes {
        let mut x = rng.tensor(shape);
        // an offset large against the spread: the shifted sums must not cancel
        for v in &mut x.data {
            *v = *v * 2.0 + 30.0;
        }
        let c = shape[1];
        let mut cases = vec![GroupNorm::instance(1e-5)];
        for g in [1, 2, 3, c] {
            if c % g == 0 {
                for per_group in [false, true] {
                    cases.push(GroupNorm {
                        groups: Some(g),
                        epsilon: 1e-4,
                        per_group,
                    });
                }
            }
        }
        for op in cases {
            let n = if op.per_group { op.groups.unwrap() } else { c };
            let scale = rng.tensor(&[n]);
            let bias = rng.tensor(&[n]);
            let want = &op.cpu(&[&x, &scale, &bias]).unwrap()[0];
            let got = gpu(&op, &[&x, &scale, &bias]);
            assert_close(&format!("{op:?} {shape:?}"), &got.data, &want.data, 2e-4);
        }
    }
    // one group per channel is InstanceNorm; the output of a constant scale 1, bias 0 has
    // mean 0 and variance ~1 per (n, c)
    let x = rng.tensor(&[2, 3, 8, 8]);
    let ones = Tensor::new(vec![3], vec![1.0; 3]).unwrap();
    let zeros = Tensor::new(vec![3], vec![0.0; 3]).unwrap();
    let inst = gpu(&GroupNorm::instance(0.0), &[&x, &ones, &zeros]);
    let grp = gpu(
        &GroupNorm {
            groups: Some(3),
            epsilon: 0.0,
            per_group: false,
        },
        &[&x, &ones, &zeros],
    );
    assert_close("instance = groups of one", &inst.data, &grp.data, 1e-6);
    for row in inst.data.chunks(64) {
        let m = row.iter().sum::<f32>() / 64.0;
        let v = row.iter().map(|a| (a - m) * (a - m)).sum::<f32>() / 64.0;
        assert!(m.abs() < 1e-4 && (v - 1.0).abs() < 1e-3, "mean {m} var {v}");
    }
    // a scale of the wrong length is a shape error naming the op and tensor
    let e = GroupNorm::instance(1e-5)
        .output_shapes(&[&[1, 4, 2, 2], &[3], &[4]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("InstanceNormalization") && e.contains("scale"),
        "{e}"
    );
    let e = GroupNorm {
        groups: Some(3),
        epsilon: 1e-5,
        per_group: false,
    }
    .output_shapes(&[&[1, 4, 2, 2], &[4], &[4]])
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("GroupNormalization") && e.contains("num_groups 3"),
        "{e}"
    );
}

#[test]
fn lp_norm_matches_cpu_twin_on_every_axis() {
    let mut rng = Rng::new(34);
    for shape in SHAPES {
        let x = rng.tensor(shape);
        let r = shape.len() as i64;
        for axis in -r..r {
            for p in [1, 2] {
                let op = LpNorm { axis, p };
                let want = &op.cpu(&[&x]).unwrap()[0];
                let got = gpu(&op, &[&x]);
                assert_close(&format!("{op:?} {shape:?}"), &got.data, &want.data, 1e-5);
            }
        }
    }
    let x = Tensor::new(vec![2, 2], vec![3.0, 4.0, -1.0, 3.0]).unwrap();
    let y = gpu(&LpNorm { axis: 1, p: 2 }, &[&x]);
    assert_close(
        "l2",
        &y.data,
        &[0.6, 0.8, -0.1f32.sqrt(), 0.9f32.sqrt()],
        1e-6,
    );
    let y = gpu(&LpNorm { axis: 0, p: 1 }, &[&x]);
    assert_close("l1", &y.data, &[0.75, 4.0 / 7.0, -0.25, 3.0 / 7.0], 1e-6);
}

// ---- load errors for bad attributes ----

fn vi(name: &str, shape: &[i64]) -> ValueInfoProto {
    onnx_common::fixed_info(name, data_type::FLOAT, shape)
}

fn node(op: &str, name: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![format!("{name}_y")],
        name: name.into(),
        op_type: op.into(),
        attribute: attrs,
        ..Default::default()
    }
}

fn model(nodes: Vec<NodeProto>, opset: i64) -> Vec<u8> {
    let outs = nodes.iter().map(|n| vi(&n.output[0], &[])).collect();
    onnx_common::model_bytes(
        GraphProto {
            node: nodes,
            name: "g".into(),
            input: vec![vi("x", &[2, 4, 3])],
            output: outs,
            initializer: vec![TensorProto {
                name: "s".into(),
                dims: vec![4],
                data_type: data_type::FLOAT,
                float_data: vec![1.0; 4],
                ..Default::default()
            }],
            ..Default::default()
        },
        opset,
    )
}

fn load_error(bytes: &[u8]) -> String {
    Session::from_bytes(bytes)
        .err()
        .expect("the model must not load")
        .to_string()
}

#[test]
fn bad_attributes_are_load_errors_naming_node_and_op() {
    let e = load_error(&model(
        vec![
            node(
                "ReduceSum",
                "rs_keep",
                &["x"],
                vec![int_attr("keepdims", 2)],
            ),
            node(
                "CumSum",
                "cs_ex",
                &["x", "x"],
                vec![int_attr("exclusive", 3)],
            ),
            node("LpNormalization", "lp3", &["x"], vec![int_attr("p", 3)]),
            node("GroupNormalization", "gn_none", &["x", "s", "s"], vec![]),
            node(
                "GroupNormalization",
                "gn_zero",
                &["x", "s", "s"],
                vec![int_attr("num_groups", 0)],
            ),
        ],
        21,
    ));
    for want in [
        "`rs_keep` (ReduceSum): keepdims must be 0 or 1, not 2",
        "`cs_ex` (CumSum): exclusive must be 0 or 1, not 3",
        "`lp3` (LpNormalization): p must be 1 or 2, not 3",
        "`gn_none` (GroupNormalization): the num_groups attribute is required",
        "`gn_zero` (GroupNormalization): num_groups must be >= 1, not 0",
    ] {
        assert!(e.contains(want), "missing {want:?} in: {e}");
    }
    // shape-level problems name the node too: axes out of range, groups not dividing C
    let e = load_error(&model(
        vec![node(
            "ReduceMax",
            "rm_axis",
            &["x"],
            vec![ints_attr("axes", &[3])],
        )],
        13,
    ));
    assert!(
        e.contains("rm_axis") && e.contains("ReduceMax") && e.contains("axis 3"),
        "{e}"
    );
    let e = load_error(&model(
        vec![node(
            "GroupNormalization",
            "gn_three",
            &["x", "s", "s"],
            vec![int_attr("num_groups", 3)],
        )],
        21,
    ));
    assert!(e.contains("gn_three") && e.contains("num_groups 3"), "{e}");
    // opset 18's scale is per group: a per-channel one is refused with the expected shape
    let e = load_error(&model(
        vec![node(
            "GroupNormalization",
            "gn18",
            &["x", "s", "s"],
            vec![int_attr("num_groups", 2)],
        )],
        18,
    ));
    assert!(
        e.contains("gn18") && e.contains("scale") && e.contains("[2]"),
        "{e}"
    );
}
