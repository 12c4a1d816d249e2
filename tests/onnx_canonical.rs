//! Canonicalisation (src/graph/passes/canonicalize.rs), the strided attention rule
//! (passes::fuse) and the conv layouts lowering picks: small ONNX graphs written the ways
//! exporters write them. Each case checks which ops are left after the passes (the rule fired)
//! and that the output matches an independent reference: the unfused, uncanonicalised session
//! (`SessionOptions::no_fuse`) and, for attention and convs, a direct f64 computation here.
mod common;
mod onnx_common;

use std::collections::HashMap;

use bevrt::internals::graph::ir::Op;
use bevrt::onnx::proto::*;
use bevrt::session::{optimize, Session, SessionOptions};
use bevrt::Tensor;
use common::Rng;
use onnx_common::{int_attr, ints_attr, str_attr};

/// A graph under construction: nodes, initializers, f32 inputs.
#[derive(Default)]
struct G {
    nodes: Vec<NodeProto>,
    inits: Vec<TensorProto>,
    inputs: Vec<(String, Vec<usize>)>,
    n: usize,
}

impl G {
    fn input(&mut self, name: &str, shape: &[usize]) -> String {
        self.inputs.push((name.into(), shape.to_vec()));
        name.into()
    }
    fn floats(&mut self, dims: &[usize], v: Vec<f32>) -> String {
        self.n += 1;
        let name = format!("c{}", self.n);
        self.inits.push(TensorProto {
            name: name.clone(),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: data_type::FLOAT,
            float_data: v,
            ..Default::default()
        });
        name
    }
    fn ints(&mut self, v: &[i64], scalar: bool) -> String {
        self.n += 1;
        let name = format!("c{}", self.n);
        self.inits.push(TensorProto {
            name: name.clone(),
            dims: if scalar { vec![] } else { vec![v.len() as i64] },
            data_type: data_type::INT64,
            int64_data: v.to_vec(),
            ..Default::default()
        });
        name
    }
    fn op(&mut self, op: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> String {
        self.n += 1;
        let out = format!("v{}", self.n);
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: format!("n{}", self.n),
            op_type: op.into(),
            attribute: attrs,
            ..Default::default()
        });
        out
    }
    fn reshape(&mut self, x: &str, shape: &[i64]) -> String {
        let s = self.ints(shape, false);
        self.op("Reshape", &[x, &s], vec![])
    }
    fn transpose(&mut self, x: &str, perm: &[i64]) -> String {
        self.op("Transpose", &[x], vec![ints_attr("perm", perm)])
    }
    fn gather(&mut self, x: &str, i: i64) -> String {
        let idx = self.ints(&[i], true);
        self.op("Gather", &[x, &idx], vec![int_attr("axis", 0)])
    }
    fn scalar_op(&mut self, op: &str, x: &str, s: f32) -> String {
        let c = self.floats(&[], vec![s]);
        self.op(op, &[x, &c], vec![])
    }
    fn softmax(&mut self, x: &str) -> String {
        self.op("Softmax", &[x], vec![int_attr("axis", -1)])
    }
    fn bytes(&self, out: &str) -> Vec<u8> {
        let graph = GraphProto {
            node: self.nodes.clone(),
            name: "g".into(),
            initializer: self.inits.clone(),
            input: self
                .inputs
                .iter()
                .map(|(n, s)| {
                    let dims: Vec<i64> = s.iter().map(|&d| d as i64).collect();
                    onnx_common::fixed_info(n, data_type::FLOAT, &dims)
                })
                .collect(),
            output: vec![onnx_common::value_info(out, data_type::FLOAT, &[])],
            ..Default::default()
        };
        onnx_common::model_bytes(graph, 17)
    }
}

/// Runs the graph canonicalised + fused and plain; checks they agree and returns (fused
/// output, op histogram after the passes).
fn run(case: &str, g: &G, out: &str, feeds: &[Tensor]) -> (Tensor, HashMap<String, usize>) {
    let bytes = g.bytes(out);
    let inputs: HashMap<String, Tensor> = g
        .inputs
        .iter()
        .zip(feeds)
        .map(|((n, _), t)| (n.clone(), t.clone()))
        .collect();
    let mut fused = Session::from_bytes(&bytes).unwrap_or_else(|e| panic!("{case}: {e}"));
    let opts = SessionOptions {
        no_fuse: true,
        ..Default::default()
    };
    let mut plain = Session::from_bytes_with(&bytes, &opts).expect("unfused load");
    let ops: HashMap<String, usize> = fused.report().ops.iter().cloned().collect();
    println!("{case}: {:?} {:?}", fused.report().fusions, ops);
    let a = fused.run(&inputs).expect("fused run").remove(out).unwrap();
    let b = plain.run(&inputs).expect("plain run").remove(out).unwrap();
    assert_eq!(a.shape, b.shape, "{case}: shape");
    onnx_common::close(&a.data, &b.data).unwrap_or_else(|e| panic!("{case} vs unfused: {e}"));
    (a, ops)
}

fn count(ops: &HashMap<String, usize>, op: &str) -> usize {
    ops.get(op).copied().unwrap_or(0)
}

#[test]
fn div_becomes_mul_and_scalar_muls_merge() {
    let mut g = G::default();
    let x = g.input("x", &[2, 3, 5]);
    let a = g.scalar_op("Div", &x, 4.0);
    let b = g.scalar_op("Mul", &a, 3.0);
    let y = g.scalar_op("Mul", &b, 0.5);
    let xt = Rng::new(1).tensor(&[2, 3, 5]);
    let (got, ops) = run("div/mul", &g, &y, std::slice::from_ref(&xt));
    assert_eq!(count(&ops, "Div"), 0, "{ops:?}");
    assert_eq!(count(&ops, "Mul"), 1, "{ops:?}");
    let want: Vec<f32> = xt.data.iter().map(|v| v / 4.0 * 3.0 * 0.5).collect();
    onnx_common::close(&got.data, &want).unwrap();
}

#[test]
fn gather_of_a_constant_index_becomes_a_slice() {
    let mut g = G::default();
    let x = g.input("x", &[3, 4, 5]);
    let i = g.ints(&[-2], true);
    let y = g.op("Gather", &[&x, &i], vec![int_attr("axis", 1)]);
    let xt = Rng::new(2).tensor(&[3, 4, 5]);
    let (got, ops) = run("gather", &g, &y, std::slice::from_ref(&xt));
    assert_eq!(count(&ops, "Gather"), 0, "{ops:?}");
    assert_eq!(count(&ops, "Slice"), 1, "{ops:?}");
    assert_eq!(got.shape, vec![3, 5]);
    let want: Vec<f32> = (0..15)
        .map(|k| xt.data[(k / 5) * 20 + 2 * 5 + k % 5])
        .collect();
    assert_eq!(got.data, want);
}

#[test]
fn layout_chains_collapse_and_identities_vanish() {
    let mut g = G::default();
    let x = g.input("x", &[2, 3, 4]);
    // Transpose -> Transpose = one Transpose; Reshape -> Reshape = one Reshape
    let t1 = g.transpose(&x, &[1, 0, 2]);
    let t2 = g.transpose(&t1, &[0, 2, 1]); // [3, 4, 2] = x permuted [1, 2, 0]
    let r1 = g.reshape(&t2, &[12, 2]);
    let r2 = g.reshape(&r1, &[3, 1, 8]);
    // a Transpose that only moves the size-1 axis: a view
    let t3 = g.transpose(&r2, &[1, 0, 2]);
    // the identity Transpose and an all-zero Pad: nothing
    let t4 = g.transpose(&t3, &[0, 1, 2]);
    let pads = g.ints(&[0; 6], false);
    let y = g.op("Pad", &[&t4, &pads], vec![]);
    let xt = Rng::new(3).tensor(&[2, 3, 4]);
    let (got, ops) = run("layout", &g, &y, std::slice::from_ref(&xt));
    assert_eq!(count(&ops, "Transpose"), 1, "{ops:?}");
    assert_eq!(count(&ops, "Pad"), 0, "{ops:?}");
    assert!(count(&ops, "Reshape") <= 1, "{ops:?}");
    assert_eq!(got.shape, vec![1, 3, 8]);
    // y[0, a, b * 2 + c] = x[c, a, b]
    let want: Vec<f32> = (0..24)
        .map(|k| {
            let (a, b, c) = (k / 8, (k % 8) / 2, k % 2);
            xt.data[c * 12 + a * 4 + b]
        })
        .collect();
    assert_eq!(got.data, want);
}

#[test]
fn a_resize_to_its_own_size_vanishes_unless_its_scale_moves_the_grid() {
    let xt = Rng::new(4).tensor(&[1, 3, 4, 6]);
    // sizes = the input's (SegFormer's decoder at its own 1/4 level), half_pixel bilinear:
    // nothing runs, the output is the input.
    let mut g = G::default();
    let x = g.input("x", &[1, 3, 4, 6]);
    let sizes = g.ints(&[1, 3, 4, 6], false);
    let attrs = || {
        vec![
            str_attr("mode", "linear"),
            str_attr("coordinate_transformation_mode", "half_pixel"),
        ]
    };
    let y = g.op("Resize", &[&x, "", "", &sizes], attrs());
    let (got, ops) = run("resize same size", &g, &y, std::slice::from_ref(&xt));
    assert_eq!(count(&ops, "Resize"), 0, "{ops:?}");
    assert_eq!(got.data, xt.data);
    // scales 1.2 on H (4 x 1.2 = 4.8 -> 4 rows): the same size, but the grid moves.
    let mut g = G::default();
    let x = g.input("x", &[1, 3, 4, 6]);
    let scales = g.floats(&[4], vec![1.0, 1.0, 1.2, 1.0]);
    let y = g.op("Resize", &[&x, "", &scales], attrs());
    let (got, ops) = run("resize scale 1.2", &g, &y, std::slice::from_ref(&xt));
    assert_eq!(count(&ops, "Resize"), 1, "{ops:?}");
    assert_eq!(got.shape, vec![1, 3, 4, 6]);
    assert_ne!(got.data, xt.data);
}

/// softmax(q k^T scale + bias) v per lead index l (f64), q [L, T, d], k, v [L, TK, d], bias
/// [L, T, TK] or empty.
fn attention_ref(
    q: &[f64],
    k: &[f64],
    v: &[f64],
    bias: &[f64],
    (l, t, tk, d): (usize, usize, usize, usize),
    scale: f64,
) -> Vec<f64> {
    let mut out = vec![0.0; l * t * d];
    for b in 0..l {
        for i in 0..t {
            let s: Vec<f64> = (0..tk)
                .map(|j| {
                    let dot: f64 = (0..d)
                        .map(|e| q[(b * t + i) * d + e] * k[(b * tk + j) * d + e])
                        .sum();
                    dot * scale + bias.get((b * t + i) * tk + j).copied().unwrap_or(0.0)
                })
                .collect();
            let m = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let den: f64 = s.iter().map(|x| (x - m).exp()).sum();
            for e in 0..d {
                let acc: f64 = (0..tk)
                    .map(|j| (s[j] - m).exp() * v[(b * tk + j) * d + e])
                    .sum();
                out[(b * t + i) * d + e] = acc / den;
            }
        }
    }
    out
}

/// timm / torchvision Swin window attention as written in PyTorch: one packed qkv Linear,
/// reshape / permute, qkv[0], qkv[1], qkv[2], q * scale, q @ k.transpose(-2, -1), + relative
/// position bias [heads, N, N], + the shift mask per window through a 5-D view, softmax, @ v,
/// transpose(1, 2).reshape. Windows of 6 (vec4 kernel), of 8 (subgroup kernel on lavapipe) and
/// head dim 3 (scalar kernel).
#[test]
fn window_attention_with_bias_and_mask_fuses() {
    for (bw, n, heads, d, nw) in [(4, 6, 2, 4, 2), (2, 8, 2, 8, 2), (3, 5, 2, 3, 3)] {
        let case = format!("window B_{bw} N{n} heads{heads} d{d} nW{nw}");
        let c = heads * d;
        let mut rng = Rng::new(17 + n as u64);
        let x = rng.tensor(&[bw, n, c]);
        let w = rng.tensor(&[c, 3 * c]);
        let bq = rng.tensor(&[3 * c]);
        let rel = rng.tensor(&[heads, n, n]);
        // a shift-style mask: 0 or -100 per (window, query, key)
        let mask: Vec<f32> = (0..nw * n * n)
            .map(|k| {
                if (k * 7 + k / n) % 5 == 0 {
                    -100.0
                } else {
                    0.0
                }
            })
            .collect();
        let scale = (d as f32).powf(-0.5);

        let mut g = G::default();
        let xi = g.input("x", &[bw, n, c]);
        let wc = g.floats(&[c, 3 * c], w.data.clone());
        let bc = g.floats(&[3 * c], bq.data.clone());
        let mm = g.op("MatMul", &[&xi, &wc], vec![]);
        let qkv = g.op("Add", &[&mm, &bc], vec![]);
        let (ci, ni, hi, di) = (c as i64, n as i64, heads as i64, d as i64);
        let r = g.reshape(&qkv, &[bw as i64, ni, 3, hi, di]);
        let p = g.transpose(&r, &[2, 0, 3, 1, 4]);
        let (q, k, v) = (g.gather(&p, 0), g.gather(&p, 1), g.gather(&p, 2));
        let q = g.scalar_op("Mul", &q, scale);
        let kt = g.transpose(&k, &[0, 1, 3, 2]);
        let s = g.op("MatMul", &[&q, &kt], vec![]);
        let relc = g.floats(&[heads, n, n], rel.data.clone());
        let s = g.op("Add", &[&s, &relc], vec![]);
        let s5 = g.reshape(&s, &[(bw / nw) as i64, nw as i64, hi, ni, ni]);
        let maskc = g.floats(&[1, nw, 1, n, n], mask.clone());
        let s5 = g.op("Add", &[&s5, &maskc], vec![]);
        let s = g.reshape(&s5, &[-1, hi, ni, ni]);
        let a = g.softmax(&s);
        let o = g.op("MatMul", &[&a, &v], vec![]);
        let o = g.transpose(&o, &[0, 2, 1, 3]);
        let y = g.reshape(&o, &[bw as i64, ni, ci]);
        let (got, ops) = run(&case, &g, &y, std::slice::from_ref(&x));
        assert_eq!(count(&ops, "TokenAttention"), 1, "{case}: {ops:?}");
        for op in ["Softmax", "Gather", "Transpose", "Slice"] {
            assert_eq!(count(&ops, op), 0, "{case}: {op} left: {ops:?}");
        }

        // the reference, from x
        let mut qkvr = vec![0f64; bw * n * 3 * c];
        for t in 0..bw * n {
            for j in 0..3 * c {
                qkvr[t * 3 * c + j] = bq.data[j] as f64
                    + (0..c)
                        .map(|i| x.data[t * c + i] as f64 * w.data[i * 3 * c + j] as f64)
                        .sum::<f64>();
            }
        }
        let split = |which: usize| -> Vec<f64> {
            let mut o = vec![0.0; bw * heads * n * d];
            for b in 0..bw {
                for h in 0..heads {
                    for i in 0..n {
                        for e in 0..d {
                            o[((b * heads + h) * n + i) * d + e] =
                                qkvr[(b * n + i) * 3 * c + which * c + h * d + e];
                        }
                    }
                }
            }
            o
        };
        let bias: Vec<f64> = (0..bw * heads * n * n)
            .map(|z| {
                let (b, h, ij) = (z / (heads * n * n), (z / (n * n)) % heads, z % (n * n));
                (rel.data[h * n * n + ij] + mask[(b % nw) * n * n + ij]) as f64
            })
            .collect();
        let dims = (bw * heads, n, n, d);
        let o = attention_ref(&split(0), &split(1), &split(2), &bias, dims, scale as f64);
        let mut want = vec![0f32; bw * n * c];
        for b in 0..bw {
            for h in 0..heads {
                for i in 0..n {
                    for e in 0..d {
                        want[(b * n + i) * c + h * d + e] =
                            o[((b * heads + h) * n + i) * d + e] as f32;
                    }
                }
            }
        }
        onnx_common::close(&got.data, &want).unwrap_or_else(|e| panic!("{case}: {e}"));
    }
}

/// Attention with q, k and v as three Linears of one input (nn.Linear each, as the shipped
/// network and many hand-written blocks have them): the three projections become one packed
/// MatMul, the attention reads q, k, v as views of it, and nothing else is left.
#[test]
fn three_projections_pack_into_one_and_attention_fuses() {
    let (b, n, heads, d) = (3, 8, 2, 4);
    let c = heads * d;
    let mut rng = Rng::new(41);
    let x = rng.tensor(&[b, n, c]);
    let mut g = G::default();
    let xi = g.input("x", &[b, n, c]);
    let (bi, ni, hi, di) = (b as i64, n as i64, heads as i64, d as i64);
    let proj = |g: &mut G, rng: &mut Rng| {
        let w = g.floats(&[c, c], rng.tensor(&[c, c]).data);
        let bias = g.floats(&[c], rng.tensor(&[c]).data);
        let mm = g.op("MatMul", &[&xi, &w], vec![]);
        let y = g.op("Add", &[&bias, &mm], vec![]);
        g.reshape(&y, &[bi, ni, hi, di])
    };
    let (q, k, v) = (
        proj(&mut g, &mut rng),
        proj(&mut g, &mut rng),
        proj(&mut g, &mut rng),
    );
    let q = g.transpose(&q, &[0, 2, 1, 3]);
    let kt = g.transpose(&k, &[0, 2, 3, 1]);
    let v = g.transpose(&v, &[0, 2, 1, 3]);
    let s = g.op("MatMul", &[&q, &kt], vec![]);
    let s = g.scalar_op("Mul", &s, 0.5);
    let a = g.softmax(&s);
    let o = g.op("MatMul", &[&a, &v], vec![]);
    let o = g.transpose(&o, &[0, 2, 1, 3]);
    let y = g.reshape(&o, &[bi, ni, c as i64]);
    let (_, ops) = run("three projections", &g, &y, std::slice::from_ref(&x));
    assert_eq!(count(&ops, "TokenAttention"), 1, "{ops:?}");
    assert_eq!(count(&ops, "MatMul"), 1, "one packed projection: {ops:?}");
    for op in ["Softmax", "Transpose", "Slice", "Add"] {
        assert_eq!(count(&ops, op), 0, "{op} left: {ops:?}");
    }

    // A gated MLP's two projections (Silu(x Wg + bg) * (x Wu + bu)) stay apart: packed, their
    // slices would be copies.
    let mut g = G::default();
    let xi = g.input("x", &[b, n, c]);
    let mut lin = |g: &mut G| {
        let w = g.floats(&[c, c], rng.tensor(&[c, c]).data);
        let bias = g.floats(&[c], rng.tensor(&[c]).data);
        let mm = g.op("MatMul", &[&xi, &w], vec![]);
        g.op("Add", &[&mm, &bias], vec![])
    };
    let (gate, up) = (lin(&mut g), lin(&mut g));
    let sig = g.op("Sigmoid", &[&gate], vec![]);
    let silu = g.op("Mul", &[&gate, &sig], vec![]);
    let y = g.op("Mul", &[&silu, &up], vec![]);
    let (_, ops) = run("gated mlp", &g, &y, std::slice::from_ref(&x));
    assert_eq!(count(&ops, "MatMul"), 2, "{ops:?}");
    assert_eq!(count(&ops, "Slice"), 0, "{ops:?}");
}

/// scaled_dot_product_attention as the legacy exporter writes it (q and k^T each multiplied by
/// sqrt(scale), a causal -inf mask added) and as a hand-written Div(sqrt d) on [B H, T, d]
/// tensors (no heads axis).
#[test]
fn sdpa_forms_fuse() {
    let (b, h, t, d) = (2, 3, 7, 8);
    let mut rng = Rng::new(5);
    let (q, k, v) = (
        rng.tensor(&[b, h, t, d]),
        rng.tensor(&[b, h, t, d]),
        rng.tensor(&[b, h, t, d]),
    );
    let f64s = |x: &Tensor| x.data.iter().map(|&v| v as f64).collect::<Vec<_>>();
    let causal: Vec<f32> = (0..t * t)
        .map(|z| {
            if z % t > z / t {
                f32::NEG_INFINITY
            } else {
                0.0
            }
        })
        .collect();
    for masked in [false, true] {
        let mut g = G::default();
        let (qi, ki, vi) = (
            g.input("q", &[b, h, t, d]),
            g.input("k", &[b, h, t, d]),
            g.input("v", &[b, h, t, d]),
        );
        let s2 = (1.0 / (d as f32).sqrt()).sqrt();
        let qs = g.scalar_op("Mul", &qi, s2);
        let kt = g.transpose(&ki, &[0, 1, 3, 2]);
        let kts = g.scalar_op("Mul", &kt, s2);
        let mut s = g.op("MatMul", &[&qs, &kts], vec![]);
        if masked {
            let m = g.floats(&[t, t], causal.clone());
            s = g.op("Add", &[&s, &m], vec![]);
        }
        let a = g.softmax(&s);
        let y = g.op("MatMul", &[&a, &vi], vec![]);
        let case = format!("sdpa legacy masked={masked}");
        let feeds = [q.clone(), k.clone(), v.clone()];
        let (got, ops) = run(&case, &g, &y, &feeds);
        assert_eq!(count(&ops, "TokenAttention"), 1, "{case}: {ops:?}");
        assert_eq!(
            count(&ops, "Softmax") + count(&ops, "Transpose"),
            0,
            "{ops:?}"
        );
        let bias: Vec<f64> = if masked {
            (0..b * h * t * t)
                .map(|z| causal[z % (t * t)] as f64)
                .collect()
        } else {
            vec![]
        };
        let scale = (s2 as f64) * (s2 as f64);
        let want = attention_ref(
            &f64s(&q),
            &f64s(&k),
            &f64s(&v),
            &bias,
            (b * h, t, t, d),
            scale,
        );
        let want: Vec<f32> = want.iter().map(|&x| x as f32).collect();
        onnx_common::close(&got.data, &want).unwrap_or_else(|e| panic!("{case}: {e}"));
    }

    // [B H, T, d] operands, the scale a Div after the product, keys from a shorter sequence
    let (l, tk) = (b * h, 4);
    let q3 = rng.tensor(&[l, t, d]);
    let k3 = rng.tensor(&[l, tk, d]);
    let v3 = rng.tensor(&[l, tk, d]);
    let mut g = G::default();
    let (qi, ki, vi) = (
        g.input("q", &[l, t, d]),
        g.input("k", &[l, tk, d]),
        g.input("v", &[l, tk, d]),
    );
    let kt = g.transpose(&ki, &[0, 2, 1]);
    let s = g.op("MatMul", &[&qi, &kt], vec![]);
    let s = g.scalar_op("Div", &s, (d as f32).sqrt());
    let a = g.softmax(&s);
    let y = g.op("MatMul", &[&a, &vi], vec![]);
    let feeds = [q3.clone(), k3.clone(), v3.clone()];
    let (got, ops) = run("div form", &g, &y, &feeds);
    assert_eq!(count(&ops, "TokenAttention"), 1, "{ops:?}");
    let scale = 1.0 / (d as f64).sqrt();
    let want = attention_ref(
        &f64s(&q3),
        &f64s(&k3),
        &f64s(&v3),
        &[],
        (l, t, tk, d),
        scale,
    );
    let want: Vec<f32> = want.iter().map(|&x| x as f32).collect();
    onnx_common::close(&got.data, &want).unwrap();
}

/// A softmax that is no attention's (its input not a product of two computed operands) is left
/// alone, and so is attention whose head dim is not contiguous in its source.
#[test]
fn non_attention_is_left_alone() {
    let (t, d) = (5, 4);
    let mut rng = Rng::new(9);
    let (q, k, v) = (
        rng.tensor(&[t, d]),
        rng.tensor(&[t, d]),
        rng.tensor(&[d, t]),
    );
    let mut g = G::default();
    let (qi, ki, vi) = (
        g.input("q", &[t, d]),
        g.input("k", &[t, d]),
        g.input("v", &[d, t]),
    );
    let kt = g.transpose(&ki, &[1, 0]);
    let s = g.op("MatMul", &[&qi, &kt], vec![]);
    let a = g.softmax(&s);
    // v^T: its head dim strides by t, not contiguous
    let vt = g.transpose(&vi, &[1, 0]);
    let y = g.op("MatMul", &[&a, &vt], vec![]);
    let (_, ops) = run("strided head dim", &g, &y, &[q, k, v]);
    assert_eq!(count(&ops, "TokenAttention"), 0, "{ops:?}");
    assert_eq!(count(&ops, "Softmax"), 1, "{ops:?}");
}

/// GridSample on a constant grid (any grid: random positions, some outside [-1, 1]) becomes
/// TableWarp for bilinear and nearest with every padding and either align_corners, against the
/// GridSample CPU twin and the unfused GridSample kernel; bicubic stays a GridSample.
#[test]
fn grid_sample_on_a_constant_grid_becomes_a_table_warp() {
    use bevrt::internals::ops::warp::{GridSample, Interp, Padding};
    use bevrt::internals::ops::Op as _;
    let mut rng = Rng::new(23);
    let x = rng.tensor(&[2, 3, 5, 7]);
    let mut grid = rng.tensor(&[2, 4, 6, 2]);
    grid.data.iter_mut().for_each(|v| *v *= 1.3);
    // exact pixel positions and a border hit, where bilinear weights are 0 or 1
    grid.data[0] = -1.0;
    grid.data[1] = 1.0;
    grid.data[2] = 0.0;
    grid.data[3] = 0.0;
    let modes = [
        ("bilinear", Interp::Bilinear),
        ("nearest", Interp::Nearest),
        ("bicubic", Interp::Bicubic),
    ];
    let pads = [
        ("zeros", Padding::Zeros),
        ("border", Padding::Border),
        ("reflection", Padding::Reflection),
    ];
    for (mname, mode) in modes {
        for (pname, padding) in pads {
            for align in [false, true] {
                let case = format!("grid {mname} {pname} align {align}");
                let mut g = G::default();
                let xi = g.input("x", &[2, 3, 5, 7]);
                let gc = g.floats(&[2, 4, 6, 2], grid.data.clone());
                let attrs = vec![
                    str_attr("mode", mname),
                    str_attr("padding_mode", pname),
                    int_attr("align_corners", align as i64),
                ];
                let y = g.op("GridSample", &[&xi, &gc], attrs);
                let (got, ops) = run(&case, &g, &y, std::slice::from_ref(&x));
                let table = mode != Interp::Bicubic;
                assert_eq!(count(&ops, "TableWarp"), table as usize, "{case}: {ops:?}");
                assert_eq!(
                    count(&ops, "GridSample"),
                    !table as usize,
                    "{case}: {ops:?}"
                );
                let twin = GridSample {
                    mode,
                    padding,
                    align_corners: align,
                };
                let want = twin.cpu(&[&x, &grid]).unwrap().remove(0);
                onnx_common::close(&got.data, &want.data)
                    .unwrap_or_else(|e| panic!("{case} vs CPU twin: {e}"));
            }
        }
    }
}

/// Direct f64 convolution (any rank of spatial dims here: 1-D or 2-D as [H, W] with H = 1),
/// explicit pads [top, left, bottom, right], the reference for the dead-tap rule.
#[allow(clippy::too_many_arguments)]
fn conv_ref(
    x: &Tensor,
    w: &Tensor,
    b: &[f32],
    group: usize,
    [sh, sw]: [usize; 2],
    [dh, dw]: [usize; 2],
    [pt, pl, pb, pr]: [usize; 4],
) -> (Vec<usize>, Vec<f32>) {
    let (n, cin, h, wd) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
    let (cout, cg, kh, kw) = (w.shape[0], w.shape[1], w.shape[2], w.shape[3]);
    let oh = (h + pt + pb - (kh - 1) * dh - 1) / sh + 1;
    let ow = (wd + pl + pr - (kw - 1) * dw - 1) / sw + 1;
    let mut y = Vec::with_capacity(n * cout * oh * ow);
    for bi in 0..n {
        for co in 0..cout {
            let ci0 = co / (cout / group) * cg;
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = b[co] as f64;
                    for ci in 0..cg {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let iy = (oy * sh + ky * dh) as i64 - pt as i64;
                                let ix = (ox * sw + kx * dw) as i64 - pl as i64;
                                if iy < 0 || ix < 0 || iy >= h as i64 || ix >= wd as i64 {
                                    continue;
                                }
                                let xv = x.data
                                    [((bi * cin + ci0 + ci) * h + iy as usize) * wd + ix as usize];
                                let wv = w.data[((co * cg + ci) * kh + ky) * kw + kx];
                                acc += xv as f64 * wv as f64;
                            }
                        }
                    }
                    y.push(acc as f32);
                }
            }
        }
    }
    (vec![n, cout, oh, ow], y)
}

/// Convs whose off-centre taps read only padding (ASPP's dilated 3x3 convs on small maps) lose
/// those kernel rows / columns: 2-D and 1-D, grouped, strided, asymmetric pads, auto_pad. Each
/// case: how many convs the rule trimmed, and the output against a direct f64 convolution and
/// the unfused session (the original dilated conv on the GPU).
#[test]
fn conv_taps_that_read_only_padding_are_dropped() {
    struct Case {
        name: &'static str,
        x: &'static [usize],
        w: &'static [usize],
        group: usize,
        strides: [usize; 2],
        dilations: [usize; 2],
        pads: [usize; 4],
        auto_pad: Option<&'static str>,
        trimmed: usize,
        /// The kernel's spatial shape after the passes.
        kernel: &'static [usize],
    }
    const BASE: Case = Case {
        name: "",
        x: &[],
        w: &[],
        group: 1,
        strides: [1, 1],
        dilations: [1, 1],
        pads: [0; 4],
        auto_pad: None,
        trimmed: 1,
        kernel: &[1, 1],
    };
    let cases = [
        // every off-centre tap in the padding: a 1x1 conv, pads 0
        Case {
            name: "aspp 3x3 dilation 12 on 6x6",
            x: &[1, 5, 6, 6],
            w: &[4, 5, 3, 3],
            dilations: [12, 12],
            pads: [12; 4],
            ..BASE
        },
        // rows: 5 taps of dilation 2 on 3 rows, the outer two dead -> 3 taps, pads 2; columns
        // all live
        Case {
            name: "5x3 rows partly dead",
            x: &[2, 3, 3, 7],
            w: &[2, 3, 5, 3],
            dilations: [2, 1],
            pads: [4, 1, 4, 1],
            kernel: &[3, 3],
            ..BASE
        },
        // stride 2, one-sided pads: the first row and the last column of taps dead
        Case {
            name: "strided, asymmetric pads",
            x: &[1, 2, 5, 5],
            w: &[3, 2, 3, 3],
            strides: [2, 2],
            dilations: [4, 4],
            pads: [4, 0, 0, 4],
            kernel: &[2, 2],
            ..BASE
        },
        Case {
            name: "depthwise dilation 3 on 3x3",
            x: &[1, 4, 3, 3],
            w: &[4, 1, 3, 3],
            group: 4,
            dilations: [3, 3],
            pads: [3; 4],
            ..BASE
        },
        Case {
            name: "SAME_UPPER dilation 6 on 4x4",
            x: &[1, 2, 4, 4],
            w: &[3, 2, 3, 3],
            dilations: [6, 6],
            pads: [6; 4],
            auto_pad: Some("SAME_UPPER"),
            ..BASE
        },
        Case {
            name: "1-D dilation 5 on 4",
            x: &[1, 2, 4],
            w: &[3, 2, 3],
            dilations: [1, 5],
            pads: [0, 5, 0, 5],
            kernel: &[1],
            ..BASE
        },
        // every tap reads the input somewhere: left alone
        Case {
            name: "3x3 pad 1",
            x: &[1, 3, 4, 4],
            w: &[2, 3, 3, 3],
            pads: [1; 4],
            trimmed: 0,
            kernel: &[3, 3],
            ..BASE
        },
    ];
    for (k, c) in cases.iter().enumerate() {
        let mut rng = Rng::new(41 + k as u64);
        let (xt, wt, bt) = (rng.tensor(c.x), rng.tensor(c.w), rng.tensor(&[c.w[0]]));
        let one_d = c.x.len() == 3;
        let mut g = G::default();
        let xi = g.input("x", c.x);
        let wi = g.floats(c.w, wt.data.clone());
        let bi = g.floats(&[c.w[0]], bt.data.clone());
        let spatial = |v: [usize; 2]| -> Vec<i64> {
            let v = v.map(|d| d as i64);
            if one_d {
                vec![v[1]]
            } else {
                v.to_vec()
            }
        };
        let mut attrs = vec![
            int_attr("group", c.group as i64),
            ints_attr("strides", &spatial(c.strides)),
            ints_attr("dilations", &spatial(c.dilations)),
        ];
        match c.auto_pad {
            Some(a) => attrs.push(str_attr("auto_pad", a)),
            None => {
                let p = c.pads.map(|d| d as i64);
                let pads = if one_d { vec![p[1], p[3]] } else { p.to_vec() };
                attrs.push(ints_attr("pads", &pads));
            }
        }
        let y = g.op("Conv", &[&xi, &wi, &bi], attrs);
        let bytes = g.bytes(&y);
        let model = bevrt::onnx::import_bytes(&bytes, None, c.name, &Default::default());
        let (graph, report) =
            optimize(model.expect("import"), &Default::default()).expect("passes");
        assert_eq!(
            report.fusions.canonical.dead_taps, c.trimmed,
            "{}: convs trimmed",
            c.name
        );
        let conv = graph.nodes.iter().find(|n| matches!(n.op, Op::Conv(_)));
        let w = conv.and_then(|n| n.input(1)).expect("a Conv with weights");
        assert_eq!(&graph.shape(w)[2..], c.kernel, "{}: kernel", c.name);
        let (got, _) = run(c.name, &g, &y, std::slice::from_ref(&xt));
        // the reference on the 2-D view of a 1-D conv
        let as_2d = |t: &Tensor| match one_d {
            true => {
                let s = &t.shape;
                Tensor::new(vec![s[0], s[1], 1, s[2]], t.data.clone()).unwrap()
            }
            false => t.clone(),
        };
        let (shape, want) = conv_ref(
            &as_2d(&xt),
            &as_2d(&wt),
            &bt.data,
            c.group,
            c.strides,
            c.dilations,
            c.pads,
        );
        let want_shape = if one_d {
            vec![shape[0], shape[1], shape[3]]
        } else {
            shape
        };
        assert_eq!(got.shape, want_shape, "{}", c.name);
        onnx_common::close(&got.data, &want).unwrap_or_else(|e| panic!("{}: {e}", c.name));
    }
}

/// 1x1 convs run on the [h, w'] view of their pixels that suits the 1x1 kernels
/// (`ConvNode::lower`: 6x6 as [1, 36], 12x12 as [2, 72], 1-D 64 as [2, 32]; 3x3 as it is), with
/// a fused residual and activation, against a direct f64 convolution.
#[test]
fn pointwise_convs_on_any_map_match_a_direct_conv() {
    for (k, x) in [
        &[2usize, 5, 6, 6][..],
        &[1, 8, 12, 12],
        &[1, 3, 20],
        &[1, 4, 3, 3],
    ]
    .into_iter()
    .enumerate()
    {
        let case = format!("1x1 on {x:?}");
        let one_d = x.len() == 3;
        let (w, ys): (Vec<usize>, Vec<usize>) = match one_d {
            true => (vec![6, x[1], 1], vec![x[0], 6, x[2]]),
            false => (vec![6, x[1], 1, 1], vec![x[0], 6, x[2], x[3]]),
        };
        let mut rng = Rng::new(61 + k as u64);
        let (xt, wt, bt, rt) = (
            rng.tensor(x),
            rng.tensor(&w),
            rng.tensor(&[6]),
            rng.tensor(&ys),
        );
        let mut g = G::default();
        let xi = g.input("x", x);
        let ri = g.input("r", &ys);
        let wi = g.floats(&w, wt.data.clone());
        let bi = g.floats(&[6], bt.data.clone());
        let c = g.op("Conv", &[&xi, &wi, &bi], vec![]);
        let a = g.op("Add", &[&c, &ri], vec![]);
        let y = g.op("Relu", &[&a], vec![]);
        let (got, ops) = run(&case, &g, &y, &[xt.clone(), rt.clone()]);
        if !one_d {
            // (the residual fusions take 2-D convs only)
            assert_eq!(ops.len(), 1, "{case}: one fused conv, {ops:?}");
        }
        let as_2d = |t: &Tensor| {
            let s = &t.shape;
            let shape = if one_d {
                vec![s[0], s[1], 1, s[2]]
            } else {
                s.clone()
            };
            Tensor::new(shape, t.data.clone()).unwrap()
        };
        let (_, conv) = conv_ref(
            &as_2d(&xt),
            &as_2d(&wt),
            &bt.data,
            1,
            [1, 1],
            [1, 1],
            [0; 4],
        );
        let want: Vec<f32> = conv
            .iter()
            .zip(&rt.data)
            .map(|(c, r)| (c + r).max(0.0))
            .collect();
        assert_eq!(got.shape, ys, "{case}");
        onnx_common::close(&got.data, &want).unwrap_or_else(|e| panic!("{case}: {e}"));
    }
}

/// Gemm with transB = 1 and a constant B (torch's Linear) takes B transposed at load: with and
/// without alpha / beta, one row (a classifier) and several, against a direct f64 product.
#[test]
fn gemm_with_a_constant_transposed_b_matches_a_direct_product() {
    for (k, (m, kk, n, alpha, beta)) in [(1, 24, 20, 1.0, 1.0), (5, 12, 8, 0.5, 2.0)]
        .into_iter()
        .enumerate()
    {
        let case = format!("gemm {m}x{kk}x{n} alpha {alpha} beta {beta}");
        let mut rng = Rng::new(71 + k as u64);
        let (at, bt, ct) = (rng.tensor(&[m, kk]), rng.tensor(&[n, kk]), rng.tensor(&[n]));
        let mut g = G::default();
        let ai = g.input("a", &[m, kk]);
        let bi = g.floats(&[n, kk], bt.data.clone());
        let ci = g.floats(&[n], ct.data.clone());
        let attrs = vec![
            int_attr("transB", 1),
            float_attr("alpha", alpha),
            float_attr("beta", beta),
        ];
        let y = g.op("Gemm", &[&ai, &bi, &ci], attrs);
        let bytes = g.bytes(&y);
        let model = bevrt::onnx::import_bytes(&bytes, None, &case, &Default::default());
        let (_, report) = optimize(model.expect("import"), &Default::default()).expect("passes");
        assert_eq!(report.fusions.canonical.gemm_b_transposed, 1, "{case}");
        let (got, _) = run(&case, &g, &y, std::slice::from_ref(&at));
        let want: Vec<f32> = (0..m * n)
            .map(|i| {
                let (r, c) = (i / n, i % n);
                let dot: f64 = (0..kk)
                    .map(|j| at.data[r * kk + j] as f64 * bt.data[c * kk + j] as f64)
                    .sum();
                (alpha as f64 * dot + beta as f64 * ct.data[c] as f64) as f32
            })
            .collect();
        assert_eq!(got.shape, vec![m, n], "{case}");
        onnx_common::close(&got.data, &want).unwrap_or_else(|e| panic!("{case}: {e}"));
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
