//! Elementwise and broadcast ops on the GPU against their CPU twins.
mod common;
use bevrt::internals::ops::elementwise::{Binary, Unary};
use bevrt::internals::ops::{run, Op};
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
    let cases: [(&[usize], &[usize]); 8] = [
        (&[7, 13], &[7, 13]),
        // same shapes of whole vec4s: binary.wgsl's vec4 entry (a partial last run of 16)
        (&[3, 4], &[3, 4]),
        (&[2, 50, 41], &[2, 50, 41]),
        (&[2, 3, 4, 5], &[3, 1, 1]),
        (&[1, 4, 1, 6], &[3, 1, 5, 1]),
        (&[5], &[2, 3, 5]),
        (&[2, 1, 3, 1, 2, 1, 2], &[1, 2, 1, 2, 1, 2, 1]),
        (&[1], &[1]),
    ];
    for (sa, sb) in cases {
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
