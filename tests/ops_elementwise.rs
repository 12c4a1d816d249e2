//! Elementwise and broadcast ops on the GPU against their CPU twins.
mod common;
use bevrt::internals::ops::elementwise::{Binary, Unary, Variadic};
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

#[test]
fn unary_ops_match_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(1);
    let ops = [
        Unary::Relu,
        Unary::LeakyRelu { alpha: 0.1 },
        Unary::Clip {
            min: -0.3,
            max: 0.5,
        },
        Unary::Sigmoid,
        Unary::Tanh,
        Unary::Erf,
        Unary::Gelu,
        Unary::GeluTanh,
        Unary::Neg,
        Unary::Exp,
        Unary::Abs,
        Unary::Identity,
        Unary::Affine {
            alpha: 2.0,
            beta: -1.0,
        },
    ];
    // odd sizes take the scalar entry; whole vec4s (4, 12, 4,100 elements: partial runs of 16) the vec4 one
    for shape in [
        vec![1],
        vec![7, 13],
        vec![2, 3, 5, 9],
        vec![1, 1, 300, 257],
        vec![4],
        vec![3, 4],
        vec![2, 50, 41, 1],
    ] {
        let mut x = rng.tensor(&shape);
        for v in &mut x.data {
            *v *= 3.0;
        }
        let gx = ctx.upload(&x).unwrap();
        for op in &ops {
            let got = ctx.download(&run(&ctx, op, &[&gx]).unwrap()[0]).unwrap();
            let want = &op.cpu(&[&x]).unwrap()[0];
            assert_close(&format!("{op:?} {shape:?}"), &got.data, &want.data, 1e-5);
        }
        let sq: Vec<f32> = x.data.iter().map(|v| v.abs()).collect();
        let xs = bevrt::tensor::Tensor::new(shape.clone(), sq).unwrap();
        let got = ctx
            .download(&run(&ctx, &Unary::Sqrt, &[&ctx.upload(&xs).unwrap()]).unwrap()[0])
            .unwrap();
        assert_close(
            "sqrt",
            &got.data,
            &Unary::Sqrt.cpu(&[&xs]).unwrap()[0].data,
            1e-5,
        );
    }
}

#[test]
fn binary_ops_broadcast_like_numpy() {
    let ctx = ctx();
    let mut rng = Rng::new(2);
    let cases: &[(&[usize], &[usize])] = &[
        (&[7, 13], &[7, 13]),
        // same shapes of whole vec4s: binary.wgsl's vec4 entry (a partial last run of 16)
        (&[3, 4], &[3, 4]),
        (&[2, 50, 41], &[2, 50, 41]),
        (&[2, 3, 4, 5], &[3, 1, 1]),
        (&[1, 4, 1, 6], &[3, 1, 5, 1]),
        (&[5], &[2, 3, 5]),
        (&[2, 1, 3, 1, 2, 1, 2], &[1, 2, 1, 2, 1, 2, 1]),
        (&[1], &[1]),
        // whole vec4s along the (merged) last axis: the broadcast vec4 entries. main_s4: a
        // per-channel operand (either side: SWAP), a scalar, a column; runs of 4, 2 and 1 vec4s
        (&[2, 3, 4, 8], &[1, 3, 1, 1]),
        (&[1, 3, 1, 1], &[2, 3, 4, 8]),
        (&[1], &[3, 5, 12]),
        (&[1, 6, 1, 20], &[2, 1, 3, 1]),
        (&[2, 6, 3, 1], &[1, 6, 1, 8]),
        // main_b4: a row, a broadcast middle axis
        (&[3, 5, 12], &[12]),
        (&[4, 1, 8], &[4, 5, 8]),
        // odd last axis with mergeable axes: the scalar entry on the merged shape
        (&[2, 3, 5, 7], &[1, 3, 1, 1]),
    ];
    for &(sa, sb) in cases {
        let (a, mut b) = (rng.tensor(sa), rng.tensor(sb));
        for v in &mut b.data {
            *v = v.abs() + 0.5; // keeps Div and Pow well conditioned
        }
        let (ga, gb) = (ctx.upload(&a).unwrap(), ctx.upload(&b).unwrap());
        for op in [
            Binary::Add,
            Binary::Sub,
            Binary::Mul,
            Binary::Div,
            Binary::Max,
            Binary::Min,
        ] {
            let got = ctx
                .download(&run(&ctx, &op, &[&ga, &gb]).unwrap()[0])
                .unwrap();
            let want = &op.cpu(&[&a, &b]).unwrap()[0];
            assert_eq!(got.shape, want.shape, "{op:?} {sa:?} {sb:?}");
            assert_close(
                &format!("{op:?} {sa:?} {sb:?}"),
                &got.data,
                &want.data,
                1e-5,
            );
        }
        let pa = bevrt::tensor::Tensor::new(
            a.shape.clone(),
            a.data.iter().map(|v| v.abs() + 0.1).collect(),
        )
        .unwrap();
        let got = ctx
            .download(&run(&ctx, &Binary::Pow, &[&ctx.upload(&pa).unwrap(), &gb]).unwrap()[0])
            .unwrap();
        assert_close(
            "pow",
            &got.data,
            &Binary::Pow.cpu(&[&pa, &b]).unwrap()[0].data,
            1e-4,
        );
    }
}

#[test]
fn bad_shapes_are_errors_naming_the_op() {
    let e = Binary::Add
        .output_shapes(&[&[2, 3], &[4, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("Add") && e.contains("[4, 3]"), "{e}");
    let e = Unary::Relu
        .output_shapes(&[&[2, 0]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("zero-sized"), "{e}");
}

#[test]
fn steady_state_allocates_nothing() {
    // Its own context: the shared one is busy with the other tests, which create pipelines.
    let ctx = bevrt::internals::gpu::Context::new().unwrap();
    let x = Rng::new(3).tensor(&[3, 5, 7]);
    let gx = ctx.upload(&x).unwrap();
    let mut counts = None;
    for _ in 0..4 {
        let y = run(&ctx, &Unary::Relu, &[&gx]).unwrap();
        let a = ctx.download(&y[0]).unwrap();
        let again = ctx
            .download(&run(&ctx, &Unary::Relu, &[&gx]).unwrap()[0])
            .unwrap();
        assert_eq!(a.data, again.data, "bit-identical runs");
        // The first iteration is the warm-up that fills the pipeline cache and buffer pool.
        counts.get_or_insert((ctx.pipelines_created(), ctx.buffers_allocated()));
    }
    let (p, b) = counts.unwrap();
    assert_eq!(ctx.pipelines_created(), p, "no new pipelines");
    assert_eq!(ctx.buffers_allocated(), b, "no new buffers");
}

/// Element by element: NaN where the twin gives NaN, the same infinity where it gives one, else
/// |got - want| <= tol * (1 + |want|).
fn assert_matches_twin(case: &str, x: &[f32], got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{case}: length");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let ok = if w.is_nan() {
            g.is_nan()
        } else if w.is_infinite() {
            g == w
        } else {
            (g - w).abs() <= tol * (1.0 + w.abs())
        };
        assert!(ok, "{case}: at {i} (x = {}), got {g}, want {w}", x[i]);
    }
}

/// Random values in [-6, 6) and the edge values: signed zeros, halves (Round's ties), tiny,
/// large (overflowing Exp), huge.
fn unary_inputs(rng: &mut Rng, n: usize) -> Vec<f32> {
    let mut v: Vec<f32> = (0..n).map(|_| rng.uniform() * 6.0).collect();
    v.extend([
        0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 1e-6, -1e-6, 30.0, -30.0, 89.0, -89.0, 100.0,
        -100.0, 1e4, -1e4, 3e38, -3e38,
    ]);
    v
}

#[test]
fn zoo_unary_ops_match_cpu_twin_with_edge_values() {
    let ctx = ctx();
    let mut rng = Rng::new(11);
    // (op, tolerance): transcendental functions of the shader's f32 builtins vs Rust's libm.
    let ops = [
        (
            Unary::HardSigmoid {
                alpha: 0.2,
                beta: 0.5,
            },
            1e-6,
        ),
        (
            Unary::HardSigmoid {
                alpha: 1.0 / 6.0,
                beta: 0.5,
            },
            1e-6,
        ),
        (Unary::HardSwish, 1e-6),
        (Unary::Elu { alpha: 0.7 }, 1e-5),
        (
            Unary::Selu {
                alpha: 1.673_263_2,
                gamma: 1.050_701,
            },
            1e-5,
        ),
        (Unary::Celu { alpha: 1.5 }, 1e-5),
        (Unary::Celu { alpha: 0.25 }, 1e-5),
        (Unary::Softplus, 1e-5),
        (Unary::Softsign, 1e-6),
        (Unary::Mish, 1e-5),
        (Unary::Neg, 0.0),
        (Unary::Abs, 0.0),
        (Unary::Exp, 1e-5),
        (Unary::Log, 1e-5),
        (Unary::Reciprocal, 1e-6),
        (Unary::Floor, 0.0),
        (Unary::Ceil, 0.0),
        (Unary::Round, 0.0),
        (Unary::Sign, 0.0),
    ];
    // 1,023 + 20 values: the scalar entry; 1,020 + 20 (whole vec4s): the vec4 entry.
    for n in [1023, 1020] {
        let x = Tensor::new(vec![n + 20], unary_inputs(&mut rng, n)).unwrap();
        let gx = ctx.upload(&x).unwrap();
        for (op, tol) in &ops {
            let got = ctx.download(&run(&ctx, op, &[&gx]).unwrap()[0]).unwrap();
            let want = &op.cpu(&[&x]).unwrap()[0];
            assert_matches_twin(
                &format!("{op:?} n={n}"),
                &x.data,
                &got.data,
                &want.data,
                *tol,
            );
        }
        // Sin and Cos: the range the models use (|x| <= 100; range reduction of huge arguments
        // is not the shader builtin's strength), absolute 2e-5 there.
        let trig: Vec<f32> = x.data.iter().map(|v| v.clamp(-100.0, 100.0)).collect();
        let xt = Tensor::new(vec![n + 20], trig).unwrap();
        let gt = ctx.upload(&xt).unwrap();
        for op in [Unary::Sin, Unary::Cos] {
            let got = ctx.download(&run(&ctx, &op, &[&gt]).unwrap()[0]).unwrap();
            let want = &op.cpu(&[&xt]).unwrap()[0];
            assert_matches_twin(
                &format!("{op:?} n={n}"),
                &xt.data,
                &got.data,
                &want.data,
                2e-5,
            );
        }
    }
}

#[test]
fn round_is_half_to_even_and_matches_its_twin() {
    let ctx = ctx();
    let x = [
        -3.5,
        -2.5,
        -1.5,
        -0.5,
        0.5,
        1.5,
        2.5,
        3.5,
        4.5,
        0.499_999_97,
        -0.499_999_97,
        2.500_000_2,
        1_048_575.5,
        -1_048_576.5,
        8_388_607.5,
    ];
    let want = [
        -4.0,
        -2.0,
        -2.0,
        -0.0,
        0.0,
        2.0,
        2.0,
        4.0,
        4.0,
        0.0,
        -0.0,
        3.0,
        1_048_576.0,
        -1_048_576.0,
        8_388_608.0,
    ];
    let t = Tensor::new(vec![x.len()], x.to_vec()).unwrap();
    let got = ctx
        .download(&run(&ctx, &Unary::Round, &[&ctx.upload(&t).unwrap()]).unwrap()[0])
        .unwrap();
    assert_eq!(got.data, want, "GPU Round");
    assert_eq!(Unary::Round.cpu(&[&t]).unwrap()[0].data, want, "CPU Round");
}

#[test]
fn prelu_and_mod_match_cpu_twin_with_broadcasting() {
    let ctx = ctx();
    let mut rng = Rng::new(12);
    let cases: [(&[usize], &[usize]); 5] = [
        (&[2, 3, 4, 5], &[3, 1, 1]), // per-channel slope
        (&[3, 4, 5], &[5]),
        (&[6, 8], &[6, 8]), // same shapes, whole vec4s: the vec4 entry
        (&[7, 3], &[1]),
        (&[2, 5], &[3, 2, 5]), // Mod broadcasts both ways (PRelu is skipped here)
    ];
    for (sa, sb) in cases {
        let mut a = rng.tensor(sa);
        a.data.iter_mut().for_each(|v| *v *= 50.0);
        let mut b = rng.tensor(sb);
        // Divisors of both signs, |b| in [0.25, 3.25).
        b.data
            .iter_mut()
            .for_each(|v| *v = v.signum() * (0.25 + 3.0 * v.abs()));
        let (ga, gb) = (ctx.upload(&a).unwrap(), ctx.upload(&b).unwrap());
        for op in [Binary::PRelu, Binary::Mod, Binary::Fmod] {
            if op == Binary::PRelu && sb.len() > sa.len() {
                continue;
            }
            let got = ctx
                .download(&run(&ctx, &op, &[&ga, &gb]).unwrap()[0])
                .unwrap();
            let want = &op.cpu(&[&a, &b]).unwrap()[0];
            assert_eq!(got.shape, want.shape, "{op:?} {sa:?} {sb:?}");
            assert_matches_twin(
                &format!("{op:?} {sa:?} {sb:?}"),
                &a.data,
                &got.data,
                &want.data,
                1e-5,
            );
        }
    }
    // Edge values: signed zeros, infinities, NaN, zero divisors (C fmod and Python's %).
    let (inf, nan) = (f32::INFINITY, f32::NAN);
    let x = [
        0.0, -0.0, 0.0, -0.0, -3.0, 3.0, -1.0, 1.0, inf, -inf, 1.0, 1.0, nan, 1.0, -4.3, 7.2, 6.0,
        -6.0,
    ];
    let y = [
        -2.0, 2.0, 2.0, -2.0, inf, inf, -inf, -inf, 2.0, 2.0, 0.0, -0.0, 2.0, nan, 2.1, -3.4, 3.0,
        3.0,
    ];
    let mod_want = [
        -0.0,
        0.0,
        0.0,
        -0.0,
        inf,
        3.0,
        -1.0,
        -inf,
        nan,
        nan,
        nan,
        nan,
        nan,
        nan,
        1.999_999_5,
        -3.000_000_5,
        0.0,
        0.0,
    ];
    let fmod_want = [
        0.0,
        -0.0,
        0.0,
        -0.0,
        -3.0,
        3.0,
        -1.0,
        1.0,
        nan,
        nan,
        nan,
        nan,
        nan,
        nan,
        -0.100_000_38,
        0.399_999_6,
        0.0,
        -0.0,
    ];
    let (tx, ty) = (
        Tensor::new(vec![x.len()], x.to_vec()).unwrap(),
        Tensor::new(vec![y.len()], y.to_vec()).unwrap(),
    );
    let (gx, gy) = (ctx.upload(&tx).unwrap(), ctx.upload(&ty).unwrap());
    for (op, want) in [(Binary::Mod, mod_want), (Binary::Fmod, fmod_want)] {
        let got = ctx
            .download(&run(&ctx, &op, &[&gx, &gy]).unwrap()[0])
            .unwrap();
        let cpu = &op.cpu(&[&tx, &ty]).unwrap()[0];
        for (name, v) in [("GPU", &got.data), ("CPU", &cpu.data)] {
            for i in 0..x.len() {
                let ok = if want[i].is_nan() {
                    v[i].is_nan()
                } else {
                    // the value (infinities exactly), and a zero's sign
                    (v[i] == want[i] || (v[i] - want[i]).abs() <= 1e-6 * (1.0 + want[i].abs()))
                        && (v[i] != 0.0 || v[i].is_sign_negative() == want[i].is_sign_negative())
                };
                assert!(
                    ok,
                    "{name} {op:?}({}, {}) = {}, want {}",
                    x[i], y[i], v[i], want[i]
                );
            }
        }
    }
}

#[test]
fn variadic_ops_chain_binary_kernels_like_their_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(13);
    let shapes: [&[usize]; 4] = [&[2, 3, 4], &[3, 1], &[4], &[1, 1, 1, 4]];
    let ts: Vec<Tensor> = shapes.iter().map(|s| rng.tensor(s)).collect();
    let gs: Vec<_> = ts.iter().map(|t| ctx.upload(t).unwrap()).collect();
    for op in [Variadic::Sum, Variadic::Mean, Variadic::Max, Variadic::Min] {
        for n in 1..=4 {
            // Inputs in a rotated order, so the broadcast grows at different steps.
            let idx: Vec<usize> = (0..n).map(|k| (k + n - 1) % 4).collect();
            let g: Vec<_> = idx.iter().map(|&i| &gs[i]).collect();
            let c: Vec<&Tensor> = idx.iter().map(|&i| &ts[i]).collect();
            let got = ctx.download(&run(&ctx, &op, &g).unwrap()[0]).unwrap();
            let want = &op.cpu(&c).unwrap()[0];
            assert_eq!(got.shape, want.shape, "{op:?} of {idx:?}");
            assert_close(&format!("{op:?} of {idx:?}"), &got.data, &want.data, 1e-6);
        }
    }
    // Mean of three is the sum over 3 (checked against plain arithmetic, not the twin).
    let mean = ctx
        .download(&run(&ctx, &Variadic::Mean, &[&gs[0], &gs[0], &gs[0]]).unwrap()[0])
        .unwrap();
    assert_close("Mean(x, x, x)", &mean.data, &ts[0].data, 1e-6);
    let e = Variadic::Sum
        .output_shapes(&[&[2, 3], &[4, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("Sum") && e.contains("[4, 3]"), "{e}");
}
