//! Comparison and logic ops, Where and Einsum: the kernels against their CPU twins on random
//! data (with broadcasting), and whole models where bools computed at run time flow between GPU
//! ops and come back as graph outputs (exact 0 / 1), at opset 13; the errors that remain.

mod common;
mod onnx_common;

use std::collections::HashMap;

use bevrt::internals::ops::einsum::Einsum;
use bevrt::internals::ops::elementwise::{Binary, Unary};
use bevrt::internals::ops::select::Where;
use bevrt::internals::ops::{run, Op};
use bevrt::onnx::proto::*;
use bevrt::session::Session;
use bevrt::tensor::Tensor;
use bevrt::DType;
use common::*;

/// Values on a coarse grid, so that equal pairs occur.
fn coarse(rng: &mut Rng, shape: &[usize]) -> Tensor {
    let mut t = rng.tensor(shape);
    for v in &mut t.data {
        *v = (*v * 3.0).round();
    }
    t
}

fn bools(rng: &mut Rng, shape: &[usize]) -> Tensor {
    let mut t = rng.tensor(shape);
    for v in &mut t.data {
        *v = if *v > 0.0 { 1.0 } else { 0.0 };
    }
    t
}

fn gpu(op: &dyn Op, ins: &[&Tensor]) -> Tensor {
    let ctx = ctx();
    let g: Vec<_> = ins.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let refs: Vec<_> = g.iter().collect();
    ctx.download(&run(&ctx, op, &refs).unwrap()[0]).unwrap()
}

#[test]
fn comparisons_and_logic_match_cpu_twin() {
    let mut rng = Rng::new(16);
    let shapes: [(&[usize], &[usize]); 4] = [
        (&[3, 4, 5], &[3, 4, 5]),
        (&[3, 4, 5], &[5]),
        (&[1, 4, 1, 6], &[3, 1, 5, 6]),
        (&[8, 16], &[8, 16]), // whole vec4s: the vec4 entry
    ];
    for (sa, sb) in shapes {
        let (a, b) = (coarse(&mut rng, sa), coarse(&mut rng, sb));
        for op in [
            Binary::Equal,
            Binary::Less,
            Binary::LessOrEqual,
            Binary::Greater,
            Binary::GreaterOrEqual,
        ] {
            let got = gpu(&op, &[&a, &b]);
            let want = &op.cpu(&[&a, &b]).unwrap()[0];
            assert_eq!(got, *want, "{op:?} {sa:?} {sb:?}");
            assert!(got.data.iter().all(|&v| v == 0.0 || v == 1.0));
            assert!(got.data.contains(&1.0) && got.data.contains(&0.0), "{op:?}");
        }
        let (a, b) = (bools(&mut rng, sa), bools(&mut rng, sb));
        for op in [Binary::And, Binary::Or, Binary::Xor] {
            let got = gpu(&op, &[&a, &b]);
            assert_eq!(got, op.cpu(&[&a, &b]).unwrap()[0], "{op:?} {sa:?} {sb:?}");
        }
        for op in [Unary::Not, Unary::ToBool] {
            let x = coarse(&mut rng, sa);
            let got = gpu(&op, &[&x]);
            assert_eq!(got, op.cpu(&[&x]).unwrap()[0], "{op:?}");
        }
    }
    // The CPU twin itself: ONNX semantics on a few points (NaN compares false, Not of 0 is 1).
    assert_eq!(Binary::Equal.apply(f32::NAN, f32::NAN), 0.0);
    assert_eq!(Binary::LessOrEqual.apply(2.0, 2.0), 1.0);
    assert_eq!(Binary::Xor.apply(1.0, 1.0), 0.0);
    assert_eq!(Unary::Not.apply(0.0), 1.0);
}

#[test]
fn where_matches_cpu_twin_with_broadcasting() {
    let mut rng = Rng::new(17);
    let cases: [[&[usize]; 3]; 4] = [
        [&[2, 2], &[2, 2], &[2, 2]],
        [&[3, 1, 5], &[4, 1], &[1]],
        [&[5], &[2, 3, 5], &[3, 1]],
        [&[1, 1, 1, 1, 1, 1, 2, 3], &[3], &[2, 1]],
    ];
    for [sc, sx, sy] in cases {
        let (c, x, y) = (bools(&mut rng, sc), rng.tensor(sx), rng.tensor(sy));
        let got = gpu(&Where, &[&c, &x, &y]);
        let want = &Where.cpu(&[&c, &x, &y]).unwrap()[0];
        assert_eq!(got, *want, "{sc:?} {sx:?} {sy:?}");
    }
    // The twin by hand: [[1, 0], [0, 1]] ? [1, 2] : 9
    let c = Tensor::new(vec![2, 2], vec![1.0, 0.0, 0.0, 1.0]).unwrap();
    let x = Tensor::new(vec![2], vec![1.0, 2.0]).unwrap();
    let y = Tensor::new(vec![], vec![9.0]).unwrap();
    assert_eq!(
        Where.cpu(&[&c, &x, &y]).unwrap()[0].data,
        vec![1.0, 9.0, 9.0, 2.0]
    );
}

/// Plain loops for `bij,bjk->bik`, the reference for the twin.
fn batch_matmul(a: &Tensor, b: &Tensor) -> Vec<f32> {
    let (nb, ni, nj, nk) = (a.shape[0], a.shape[1], a.shape[2], b.shape[2]);
    let mut out = vec![0.0; nb * ni * nk];
    for q in 0..nb {
        for i in 0..ni {
            for k in 0..nk {
                out[(q * ni + i) * nk + k] = (0..nj)
                    .map(|j| a.data[(q * ni + i) * nj + j] * b.data[(q * nj + j) * nk + k])
                    .sum();
            }
        }
    }
    out
}

#[test]
fn einsum_kernel_matches_cpu_twin() {
    let mut rng = Rng::new(18);
    let a = rng.tensor(&[3, 4, 5]);
    let b = rng.tensor(&[3, 5, 6]);
    let e = Einsum::parse("bij, bjk -> bik").unwrap();
    assert_close(
        "twin",
        &e.cpu(&[&a, &b]).unwrap()[0].data,
        &batch_matmul(&a, &b),
        1e-5,
    );
    let cases: Vec<(&str, Vec<Vec<usize>>)> = vec![
        ("bij,bjk->bik", vec![vec![3, 4, 5], vec![3, 5, 6]]),
        ("ij,kj->ik", vec![vec![7, 9], vec![5, 9]]),
        ("i,i", vec![vec![33], vec![33]]),
        ("i,j->ij", vec![vec![4], vec![6]]),
        ("ij->ji", vec![vec![3, 4]]),
        ("ij->i", vec![vec![3, 4]]),
        ("...ii->...i", vec![vec![2, 3, 5, 5]]),
        ("ii", vec![vec![6, 6]]),
        ("bhqd,bhkd->bhqk", vec![vec![1, 2, 5, 8], vec![1, 2, 7, 8]]),
        ("...ij,...jk", vec![vec![2, 1, 3, 4], vec![5, 4, 2]]),
        ("->", vec![vec![]]),
    ];
    for (eq, shapes) in cases {
        let e = Einsum::parse(eq).unwrap();
        let ins: Vec<Tensor> = shapes.iter().map(|s| rng.tensor(s)).collect();
        let refs: Vec<&Tensor> = ins.iter().collect();
        let want = &e.cpu(&refs).unwrap()[0];
        let got = gpu(&e, &refs);
        assert_eq!(got.shape, want.shape, "{eq}");
        assert_close(eq, &got.data, &want.data, 1e-5);
    }
    for bad in ["ij,jk,kl->il", "ij->iz", "i.j->i", "ij->ii"] {
        assert!(Einsum::parse(bad).is_err(), "{bad}");
    }
}

// ---- Whole models: bools computed at run time ----

fn vi(name: &str, elem: i32, dims: &[i64]) -> ValueInfoProto {
    onnx_common::fixed_info(name, elem, dims)
}

fn node(op: &str, inputs: &[&str], output: &str, attrs: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: format!("{op}_{output}"),
        op_type: op.into(),
        attribute: attrs,
        ..Default::default()
    }
}

fn model(
    nodes: Vec<NodeProto>,
    inputs: Vec<ValueInfoProto>,
    outputs: Vec<ValueInfoProto>,
) -> Vec<u8> {
    onnx_common::model_bytes(
        GraphProto {
            node: nodes,
            name: "g".into(),
            input: inputs,
            output: outputs,
            ..Default::default()
        },
        13,
    )
}

fn cast_to(code: i64) -> Vec<AttributeProto> {
    vec![AttributeProto {
        name: "to".into(),
        r#type: attribute_type::INT,
        i: code,
        ..Default::default()
    }]
}

#[test]
fn runtime_bools_flow_between_gpu_ops_and_come_back_exact() {
    let f = data_type::FLOAT;
    let b = data_type::BOOL;
    // m = x < y; p = x > 0; q = Not(m) And p; r = m Or p; s = m Xor p; w = Where(q, x, y);
    // e = Equal(m, p) (a comparison of bools); z = Cast(x, bool); v = Cast(m, float) + 0
    let bytes = model(
        vec![
            node("Less", &["x", "y"], "m", vec![]),
            node("Greater", &["x", "zero"], "p", vec![]),
            node("Not", &["m"], "nm", vec![]),
            node("And", &["nm", "p"], "q", vec![]),
            node("Or", &["m", "p"], "r", vec![]),
            node("Xor", &["m", "p"], "s", vec![]),
            node("Where", &["q", "x", "y"], "w", vec![]),
            node("Equal", &["m", "p"], "e", vec![]),
            node("Cast", &["x"], "z", cast_to(9)),
            node("Cast", &["m"], "v", cast_to(1)),
        ],
        vec![
            vi("x", f, &[2, 3, 4]),
            vi("y", f, &[4]),
            vi("zero", f, &[1]),
        ],
        vec![
            vi("q", b, &[2, 3, 4]),
            vi("r", b, &[2, 3, 4]),
            vi("s", b, &[2, 3, 4]),
            vi("w", f, &[2, 3, 4]),
            vi("e", b, &[2, 3, 4]),
            vi("z", b, &[2, 3, 4]),
            vi("v", f, &[2, 3, 4]),
        ],
    );
    let mut s = Session::from_bytes(&bytes).unwrap();
    for o in s.outputs() {
        let want = if o.name == "w" || o.name == "v" {
            DType::F32
        } else {
            DType::I64
        };
        assert_eq!(o.dtype, want, "{}", o.name);
    }
    let mut rng = Rng::new(19);
    let x = coarse(&mut rng, &[2, 3, 4]);
    let y = coarse(&mut rng, &[4]);
    let zero = Tensor::new(vec![1], vec![0.0]).unwrap();
    let feeds: HashMap<String, Tensor> = [("x", &x), ("y", &y), ("zero", &zero)]
        .into_iter()
        .map(|(k, t)| (k.to_string(), t.clone()))
        .collect();
    let out = s.run_typed(&feeds).unwrap();
    let n = x.data.len();
    let (mut q, mut r, mut sx, mut w, mut e, mut z, mut v) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    for i in 0..n {
        let (xv, yv) = (x.data[i], y.data[i % 4]);
        let (m, p) = (xv < yv, xv > 0.0);
        q.push((!m && p) as i64);
        r.push((m || p) as i64);
        sx.push((m != p) as i64);
        w.push(if !m && p { xv } else { yv });
        e.push((m == p) as i64);
        z.push((xv != 0.0) as i64);
        v.push(m as i64 as f32);
    }
    let ints = |k: &str| out[k].as_i64();
    assert_eq!(out["q"].dtype(), DType::I64);
    assert_eq!(ints("q"), q);
    assert_eq!(ints("r"), r);
    assert_eq!(ints("s"), sx);
    assert_eq!(ints("e"), e);
    assert_eq!(ints("z"), z);
    assert_eq!(out["w"].as_f32(), w);
    assert_eq!(out["v"].as_f32(), v);
    assert!(q.contains(&1) && q.contains(&0));
}

#[test]
fn einsum_model_runs_as_matmul_and_as_its_own_kernel() {
    let f = data_type::FLOAT;
    let eq = |s: &str| {
        vec![AttributeProto {
            name: "equation".into(),
            r#type: attribute_type::STRING,
            s: s.as_bytes().to_vec(),
            ..Default::default()
        }]
    };
    let bytes = model(
        vec![
            node("Einsum", &["a", "b"], "c", eq("bij,bjk->bik")),
            node("Einsum", &["c"], "t", eq("bik->kb")),
        ],
        vec![vi("a", f, &[2, 3, 4]), vi("b", f, &[2, 4, 5])],
        vec![vi("c", f, &[2, 3, 5]), vi("t", f, &[5, 2])],
    );
    let mut s = Session::from_bytes(&bytes).unwrap();
    assert!(s
        .plan()
        .unwrap()
        .labels
        .iter()
        .any(|l| l.contains("Einsum")));
    let mut rng = Rng::new(20);
    let (a, b) = (rng.tensor(&[2, 3, 4]), rng.tensor(&[2, 4, 5]));
    let feeds: HashMap<String, Tensor> =
        [("a".to_string(), a.clone()), ("b".to_string(), b.clone())]
            .into_iter()
            .collect();
    let out = s.run(&feeds).unwrap();
    let c = batch_matmul(&a, &b);
    assert_close("c", &out["c"].data, &c, 1e-5);
    let mut t = vec![0.0; 10];
    for q in 0..2 {
        for i in 0..3 {
            for k in 0..5 {
                t[k * 2 + q] += c[(q * 3 + i) * 5 + k];
            }
        }
    }
    assert_close("t", &out["t"].data, &t, 1e-5);
}

#[test]
fn unsupported_integer_work_is_still_refused_with_the_node_named() {
    let f = data_type::FLOAT;
    // Arithmetic on a runtime bool: refused.
    let bytes = model(
        vec![
            node("Less", &["x", "y"], "m", vec![]),
            node("Cast", &["m"], "mi", cast_to(7)),
            node("Add", &["mi", "mi"], "o", vec![]),
        ],
        vec![vi("x", f, &[4]), vi("y", f, &[4])],
        vec![vi("o", data_type::INT64, &[4])],
    );
    let err = Session::from_bytes(&bytes)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("Add_o") && err.contains("int64 at run time"),
        "{err}"
    );
    // A float computed at run time cast to int64: refused (no GPU integers).
    let bytes = model(
        vec![node("Cast", &["x"], "o", cast_to(7))],
        vec![vi("x", f, &[4])],
        vec![vi("o", data_type::INT64, &[4])],
    );
    let err = Session::from_bytes(&bytes)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("Cast_o") && err.contains("float32"), "{err}");
    // Not of a float, an Einsum of three operands: refused at load, naming the node.
    let bytes = model(
        vec![node("Not", &["x"], "o", vec![])],
        vec![vi("x", f, &[4])],
        vec![vi("o", data_type::BOOL, &[4])],
    );
    let err = Session::from_bytes(&bytes)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("Not_o") && err.contains("bool"), "{err}");
    let bytes = model(
        vec![node(
            "Einsum",
            &["x", "x", "x"],
            "o",
            vec![AttributeProto {
                name: "equation".into(),
                r#type: attribute_type::STRING,
                s: b"i,i,i->i".to_vec(),
                ..Default::default()
            }],
        )],
        vec![vi("x", f, &[4])],
        vec![vi("o", f, &[4])],
    );
    let err = Session::from_bytes(&bytes)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("Einsum") && err.contains("3 operands"),
        "{err}"
    );
}
