//! The layout ops through the importer at each opset form from 11 to 21 (attributes that became
//! inputs: Pad's pads / constant_value at 11 and axes at 18, wrap at 19; TopK's K; Scatter's
//! reductions at 16 / 18), each model's output against the op's CPU twin, TopK's int64
//! Indices computed on the GPU as a graph output, and bad attributes reported at load with the
//! node and op named.
mod common;
mod onnx_common;

use std::collections::HashMap;

use bevrt::internals::ops::depth_to_space::DepthToSpace;
use bevrt::internals::ops::pad::{Pad, PadMode};
use bevrt::internals::ops::scatter::{scatter_targets, Reduction, Scatter, ScatterKind};
use bevrt::internals::ops::tile::Tile;
use bevrt::internals::ops::Op;
use bevrt::onnx::proto::*;
use bevrt::session::{Session, SessionOptions};
use bevrt::{HostTensor, Tensor};
use common::Rng;
use onnx_common::{f32_tensor as floats, int_attr, str_attr};

fn vi(name: &str, elem: i32, dims: &[usize]) -> ValueInfoProto {
    let dims: Vec<i64> = dims.iter().map(|&d| d as i64).collect();
    onnx_common::fixed_info(name, elem, &dims)
}

fn ints(name: &str, dims: &[i64], v: &[i64]) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: data_type::INT64,
        int64_data: v.to_vec(),
        ..Default::default()
    }
}

/// One node `op` at `opset` on float inputs (name, shape) and constant initializers.
struct Case {
    op: &'static str,
    opset: i64,
    inputs: Vec<&'static str>,
    feeds: Vec<(&'static str, Tensor)>,
    inits: Vec<TensorProto>,
    attrs: Vec<AttributeProto>,
    outputs: Vec<(&'static str, i32)>,
}

impl Case {
    fn bytes(&self) -> Vec<u8> {
        onnx_common::model_bytes(
            GraphProto {
                node: vec![NodeProto {
                    input: self.inputs.iter().map(|s| s.to_string()).collect(),
                    output: self.outputs.iter().map(|o| o.0.to_string()).collect(),
                    name: format!("{}_node", self.op),
                    op_type: self.op.into(),
                    attribute: self.attrs.clone(),
                    ..Default::default()
                }],
                name: "g".into(),
                initializer: self.inits.clone(),
                input: self
                    .feeds
                    .iter()
                    .map(|(n, t)| vi(n, data_type::FLOAT, &t.shape))
                    .collect(),
                output: self.outputs.iter().map(|(n, ty)| vi(n, *ty, &[])).collect(),
                ..Default::default()
            },
            self.opset,
        )
    }
    fn run(&self) -> HashMap<String, HostTensor> {
        let mut s = Session::from_bytes_with(&self.bytes(), &SessionOptions::default())
            .unwrap_or_else(|e| panic!("{} opset {}: {e}", self.op, self.opset));
        let feeds: HashMap<String, HostTensor> = self
            .feeds
            .iter()
            .map(|(n, t)| (n.to_string(), HostTensor::from(t.clone())))
            .collect();
        s.run_host(&feeds).unwrap()
    }
    fn load_error(&self) -> String {
        match Session::from_bytes_with(&self.bytes(), &SessionOptions::default()) {
            Ok(_) => panic!("{} opset {}: loaded", self.op, self.opset),
            Err(e) => e.to_string(),
        }
    }
}

fn one(op: &'static str, opset: i64, x: &Tensor, extra: Vec<(&'static str, TensorProto)>) -> Case {
    let mut inputs = vec!["x"];
    let mut inits = Vec::new();
    for (n, t) in extra {
        inputs.push(n);
        if !n.is_empty() {
            inits.push(t);
        }
    }
    Case {
        op,
        opset,
        inputs,
        feeds: vec![("x", x.clone())],
        inits,
        attrs: vec![],
        outputs: vec![("y", data_type::FLOAT)],
    }
}

fn check(case: &str, got: &HostTensor, want: &Tensor) {
    assert_eq!(got.shape, want.shape, "{case}: shape");
    assert_eq!(got.as_f32(), want.data, "{case}");
}

#[test]
fn pad_tile_depth_space_at_every_opset_form() {
    let mut rng = Rng::new(71);
    let x = rng.tensor(&[1, 2, 3, 4]);
    for opset in [11, 13, 18, 19, 21] {
        // pads and constant_value as inputs
        let mut c = one(
            "Pad",
            opset,
            &x,
            vec![
                ("pads", ints("pads", &[8], &[0, 0, 1, 2, 0, 1, 0, -1])),
                ("cv", floats("cv", &[], &[2.5])),
            ],
        );
        let want = Pad {
            mode: PadMode::Constant,
            pads: vec![0, 0, 1, 2, 0, 1, 0, -1],
            value: 2.5,
        }
        .cpu(&[&x])
        .unwrap()
        .remove(0);
        check(&format!("Pad constant opset {opset}"), &c.run()["y"], &want);
        for mode in ["reflect", "edge"] {
            c.attrs = vec![str_attr("mode", mode)];
            c.inputs.truncate(2);
            c.inits.truncate(1);
            let m = if mode == "reflect" {
                PadMode::Reflect
            } else {
                PadMode::Edge
            };
            let want = Pad {
                mode: m,
                pads: vec![0, 0, 1, 2, 0, 1, 0, -1],
                value: 0.0,
            }
            .cpu(&[&x])
            .unwrap()
            .remove(0);
            check(&format!("Pad {mode} opset {opset}"), &c.run()["y"], &want);
        }
        if opset >= 18 {
            // axes: pads for axes 3 and -2 only, omitted constant_value (0)
            let c = one(
                "Pad",
                opset,
                &x,
                vec![
                    ("pads", ints("pads", &[4], &[1, 2, 3, 0])),
                    ("", ints("", &[], &[])),
                    ("axes", ints("axes", &[2], &[3, -2])),
                ],
            );
            let want = Pad {
                mode: PadMode::Constant,
                pads: vec![0, 0, 2, 1, 0, 0, 0, 3],
                value: 0.0,
            }
            .cpu(&[&x])
            .unwrap()
            .remove(0);
            check(&format!("Pad axes opset {opset}"), &c.run()["y"], &want);
        }
        if opset >= 19 {
            let mut c = one(
                "Pad",
                opset,
                &x,
                vec![("pads", ints("pads", &[8], &[0, 0, 2, 3, 0, 0, 1, 5]))],
            );
            c.attrs = vec![str_attr("mode", "wrap")];
            let want = Pad {
                mode: PadMode::Wrap,
                pads: vec![0, 0, 2, 3, 0, 0, 1, 5],
                value: 0.0,
            }
            .cpu(&[&x])
            .unwrap()
            .remove(0);
            check(&format!("Pad wrap opset {opset}"), &c.run()["y"], &want);
        }
        // Tile
        let c = one(
            "Tile",
            opset,
            &x,
            vec![("reps", ints("reps", &[4], &[2, 1, 2, 3]))],
        );
        let want = Tile {
            repeats: vec![2, 1, 2, 3],
        }
        .cpu(&[&x])
        .unwrap()
        .remove(0);
        check(&format!("Tile opset {opset}"), &c.run()["y"], &want);
    }
    let x = rng.tensor(&[2, 8, 4, 2]);
    for opset in [11, 13, 21] {
        for (op, mode) in [
            ("DepthToSpace", "DCR"),
            ("DepthToSpace", "CRD"),
            ("SpaceToDepth", "DCR"),
        ] {
            let mut c = one(op, opset, &x, vec![]);
            c.attrs = vec![int_attr("blocksize", 2), str_attr("mode", mode)];
            if op == "SpaceToDepth" {
                c.attrs.pop(); // SpaceToDepth has no mode before opset 28
            }
            let want = DepthToSpace {
                blocksize: 2,
                crd: mode == "CRD",
                to_depth: op == "SpaceToDepth",
            }
            .cpu(&[&x])
            .unwrap()
            .remove(0);
            check(&format!("{op} {mode} opset {opset}"), &c.run()["y"], &want);
        }
    }
}

#[test]
fn topk_indices_and_scatter_reductions_through_sessions() {
    let x = Tensor::new(vec![2, 5], vec![3., 1., 4., 1., 5., 9., 2., 6., 5., 3.]).unwrap();
    for opset in [11, 21] {
        for largest in [1, 0] {
            let mut c = one("TopK", opset, &x, vec![("k", ints("k", &[1], &[3]))]);
            c.attrs = vec![int_attr("largest", largest)];
            c.outputs = vec![("values", data_type::FLOAT), ("indices", data_type::INT64)];
            let out = c.run();
            let (v, i) = if largest == 1 {
                (vec![5., 4., 3., 9., 6., 5.], vec![4, 2, 0, 0, 2, 3])
            } else {
                // the tied 1s: the lower index first
                (vec![1., 1., 3., 2., 3., 5.], vec![1, 3, 0, 1, 4, 3])
            };
            assert_eq!(out["values"].as_f32(), v, "TopK values opset {opset}");
            assert_eq!(out["indices"].as_i64(), i, "TopK indices opset {opset}");
            assert_eq!(out["indices"].dtype(), bevrt::DType::I64);
        }
    }
    let mut rng = Rng::new(72);
    let data = rng.tensor(&[4, 3]);
    let upd = rng.tensor(&[3, 3]);
    for (opset, red) in [
        (11, "none"),
        (16, "add"),
        (16, "mul"),
        (18, "max"),
        (18, "min"),
    ] {
        let r = match red {
            "none" => Reduction::None,
            "add" => Reduction::Add,
            "mul" => Reduction::Mul,
            "max" => Reduction::Max,
            _ => Reduction::Min,
        };
        // ScatterND with a duplicate row, ScatterElements along axis 1 with duplicates
        let nd_idx = [1i64, 3, -3];
        let mut c = Case {
            op: "ScatterND",
            opset,
            inputs: vec!["x", "i", "u"],
            feeds: vec![("x", data.clone()), ("u", upd.clone())],
            inits: vec![ints("i", &[3, 1], &nd_idx)],
            attrs: if red == "none" {
                vec![]
            } else {
                vec![str_attr("reduction", red)]
            },
            outputs: vec![("y", data_type::FLOAT)],
        };
        let t = scatter_targets(ScatterKind::Nd, &[4, 3], &nd_idx, &[3, 1], &[3, 3]).unwrap();
        let want = Scatter {
            name: "ScatterND",
            reduction: r,
            targets: t,
        }
        .cpu(&[&data, &upd])
        .unwrap()
        .remove(0);
        check(
            &format!("ScatterND {red} opset {opset}"),
            &c.run()["y"],
            &want,
        );
        let el_idx = [0i64, 0, 2, 1, -1, 1, 2, 2, 0];
        c.op = "ScatterElements";
        c.inits = vec![ints("i", &[3, 3], &el_idx)];
        c.attrs.push(int_attr("axis", 1));
        let kind = ScatterKind::Elements { axis: 1 };
        let t = scatter_targets(kind, &[4, 3], &el_idx, &[3, 3], &[3, 3]).unwrap();
        let want = Scatter {
            name: "ScatterElements",
            reduction: r,
            targets: t,
        }
        .cpu(&[&data, &upd])
        .unwrap()
        .remove(0);
        check(
            &format!("ScatterElements {red} opset {opset}"),
            &c.run()["y"],
            &want,
        );
    }
}

#[test]
fn bad_attributes_name_node_and_op() {
    let x = Tensor::new(vec![1, 4, 2, 2], vec![0.0; 16]).unwrap();
    let cases: Vec<(Case, &str)> = vec![
        (
            {
                let mut c = one("Pad", 13, &x, vec![("pads", ints("pads", &[8], &[0; 8]))]);
                c.attrs = vec![str_attr("mode", "mirror")];
                c
            },
            "mode `mirror`",
        ),
        (
            {
                let mut c = one("Pad", 18, &x, vec![("pads", ints("pads", &[8], &[0; 8]))]);
                c.attrs = vec![str_attr("mode", "wrap")];
                c
            },
            "from opset 19",
        ),
        (
            {
                let mut c = one("DepthToSpace", 13, &x, vec![]);
                c.attrs = vec![int_attr("blocksize", 0)];
                c
            },
            "blocksize 0",
        ),
        (
            {
                let mut c = one("DepthToSpace", 13, &x, vec![]);
                c.attrs = vec![int_attr("blocksize", 2), str_attr("mode", "RCD")];
                c
            },
            "mode `RCD`",
        ),
        (
            {
                let mut c = one("DepthToSpace", 13, &x, vec![]);
                c.attrs = vec![int_attr("blocksize", 3)];
                c
            },
            "multiple of blocksize^2",
        ),
        (
            {
                let mut c = one(
                    "ScatterElements",
                    18,
                    &x,
                    vec![
                        ("i", ints("i", &[1, 1, 1, 1], &[0])),
                        ("u", floats("u", &[1, 1, 1, 1], &[1.0])),
                    ],
                );
                c.attrs = vec![str_attr("reduction", "mean")];
                c
            },
            "reduction `mean`",
        ),
        (
            one(
                "Tile",
                13,
                &x,
                vec![("reps", ints("reps", &[3], &[1, 2, 3]))],
            ),
            "one count per axis",
        ),
        (
            one("TopK", 11, &x, vec![("k", ints("k", &[1], &[3]))]),
            "exceeds axis",
        ),
    ];
    for (c, want) in cases {
        let e = c.load_error();
        assert!(e.contains(want), "{}: {e}", c.op);
        assert!(
            e.contains(&format!("{}_node", c.op)) && e.contains(c.op),
            "{}: {e}",
            c.op
        );
    }
}

#[test]
fn trilu_gather_elements_one_hot_at_their_opsets() {
    use bevrt::internals::ops::gather_elements::GatherElements;
    use bevrt::internals::ops::one_hot::OneHot;
    use bevrt::internals::ops::trilu::Trilu;
    let mut rng = Rng::new(73);
    let x = rng.tensor(&[2, 4, 5]);
    for opset in [14, 21] {
        for (upper, k) in [(1, -1i64), (0, 2)] {
            let mut c = one("Trilu", opset, &x, vec![("k", ints("k", &[], &[k]))]);
            c.attrs = vec![int_attr("upper", upper)];
            let want = Trilu {
                upper: upper == 1,
                k,
            }
            .cpu(&[&x])
            .unwrap()
            .remove(0);
            check(
                &format!("Trilu {upper} {k} opset {opset}"),
                &c.run()["y"],
                &want,
            );
        }
    }
    let idx = [3i64, -1, 0, 2, 1, -4, 0, 0, 3, 2, 1, 1];
    for opset in [11, 13, 21] {
        let mut c = one(
            "GatherElements",
            opset,
            &x,
            vec![("i", ints("i", &[2, 3, 2], &idx))],
        );
        c.attrs = vec![int_attr("axis", -2)];
        let want = GatherElements {
            axis: 1,
            indices: idx.to_vec(),
            indices_shape: vec![2, 3, 2],
        }
        .cpu(&[&x])
        .unwrap()
        .remove(0);
        check(
            &format!("GatherElements opset {opset}"),
            &c.run()["y"],
            &want,
        );
    }
    // OneHot with indices fed at run time (float), depth and values constant
    let ind = Tensor::new(vec![2, 3], vec![0., 2., -1., 4., -3., 1.]).unwrap();
    let vals = Tensor::new(vec![2], vec![0.5, 3.0]).unwrap();
    for opset in [11, 21] {
        let mut c = one(
            "OneHot",
            opset,
            &ind,
            vec![
                ("d", floats("d", &[], &[3.0])),
                ("v", floats("v", &[2], &vals.data)),
            ],
        );
        c.attrs = vec![int_attr("axis", 1)];
        let want = OneHot { axis: 1, depth: 3 }
            .cpu(&[&ind, &vals])
            .unwrap()
            .remove(0);
        check(&format!("OneHot opset {opset}"), &c.run()["y"], &want);
        assert_eq!(want.shape, [2, 3, 3]);
        assert_eq!(
            want.data.iter().filter(|&&v| v == 3.0).count(),
            5,
            "4 is out of range"
        );
    }
}
