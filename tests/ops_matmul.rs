//! MatMul (batch broadcasting, 1-D promotion, fused bias / epilogue) and Gemm (alpha, beta,
//! transposes, C broadcast) against the CPU twin.
mod common;
use bevrt::internals::ops::conv::{Epilogue, Residual};
use bevrt::internals::ops::elementwise::Unary;
use bevrt::internals::ops::matmul::{Gemm, MatMul};
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

fn check(
    ctx: &bevrt::internals::gpu::Context,
    rng: &mut Rng,
    op: &dyn Op,
    shapes: &[&[usize]],
    want_shape: &[usize],
) -> Vec<f32> {
    let inputs: Vec<Tensor> = shapes.iter().map(|s| rng.tensor(s)).collect();
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let want = op.cpu(&refs).unwrap().remove(0);
    assert_eq!(want.shape, want_shape, "{shapes:?}");
    let gpu: Vec<_> = inputs.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let grefs: Vec<_> = gpu.iter().collect();
    let got = ctx.download(&run(ctx, op, &grefs).unwrap()[0]).unwrap();
    assert_eq!(got.shape, want.shape);
    assert_close(
        &format!("{} {shapes:?}", op.name()),
        &got.data,
        &want.data,
        1e-4,
    );
    got.data
}

/// A MatMul with a bias input (`const_b`: B is a constant) and `epilogue`.
fn with_bias(const_b: bool, epilogue: Epilogue) -> MatMul {
    MatMul {
        bias: true,
        const_b,
        epilogue,
        kernel: None,
    }
}

/// ReLU with the residual added before or after it.
fn relu_res(residual: Residual) -> Epilogue {
    Epilogue {
        activation: Some(Unary::Relu),
        residual: Some(residual),
    }
}

/// Prepares `op` on random inputs of `shapes`; on 8-lane subgroups its first dispatch's label
/// must start with `kernel`; runs it twice (bit-identical) against the twin.
fn check_kernel(
    ctx: &bevrt::internals::gpu::Context,
    rng: &mut Rng,
    op: &dyn Op,
    (shapes, out): (&[&[usize]], &[usize]),
    kernel: &str,
) -> String {
    let inputs: Vec<Tensor> = shapes.iter().map(|s| rng.tensor(s)).collect();
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let want = op.cpu(&refs).unwrap().remove(0);
    assert_eq!(want.shape, out);
    let gpu: Vec<_> = inputs.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let grefs: Vec<_> = gpu.iter().collect();
    let y = ctx.empty(out, bevrt::tensor::DType::F32).unwrap();
    let p = op.prepare(ctx, &grefs, &[&y]).unwrap();
    let label = p.dispatches[0].label.clone();
    if ctx.has_subgroups_of_8() {
        assert!(label.starts_with(kernel), "{shapes:?}: {label}");
    }
    let mut runs = Vec::new();
    for _ in 0..2 {
        ctx.run(&p.dispatches).unwrap();
        runs.push(ctx.download(&y).unwrap().data);
    }
    assert_close(&format!("{shapes:?}"), &runs[0], &want.data, 1e-4);
    assert_eq!(runs[0], runs[1], "{shapes:?}: not bit-identical");
    label
}

#[test]
fn matmul_broadcasts_and_promotes_like_onnx() {
    let ctx = ctx();
    let mut rng = Rng::new(30);
    let mm = MatMul::default();
    // The last six are vec4-eligible (row-major, K and N multiples of 4: matmul_v4.wgsl),
    // with M not a multiple of 4 and broadcast batches among them; two take its 8 x 8 blocks
    // (M >= 8, N % 8 == 0), one with M = 13.
    let cases: [(&[&[usize]], &[usize]); 16] = [
        (&[&[7, 13], &[13, 5]], &[7, 5]),
        (&[&[1, 1], &[1, 1]], &[1, 1]),
        (&[&[3, 9, 6], &[3, 6, 11]], &[3, 9, 11]),
        (&[&[2, 1, 5, 4], &[3, 4, 8]], &[2, 3, 5, 8]),
        (&[&[4, 6, 3], &[3, 5]], &[4, 6, 5]),
        (&[&[6], &[6, 7]], &[7]),
        (&[&[2, 5, 6], &[6]], &[2, 5]),
        (&[&[9], &[9]], &[]),
        (&[&[5], &[2, 5, 3]], &[2, 3]),
        (&[&[33, 17], &[17, 70]], &[33, 70]),
        (&[&[7, 12], &[12, 8]], &[7, 8]),
        (&[&[3, 9, 16], &[16, 20]], &[3, 9, 20]),
        (&[&[2, 1, 5, 8], &[3, 8, 4]], &[2, 3, 5, 4]),
        (&[&[40, 16, 32], &[32, 16]], &[40, 16, 16]),
        (&[&[1, 4], &[4, 260]], &[1, 260]),
        (&[&[2, 13, 8], &[8, 24]], &[2, 13, 24]),
    ];
    for (shapes, out) in cases {
        check(&ctx, &mut rng, &mm, shapes, out);
    }
}

#[test]
fn matmul_fused_bias_and_epilogue() {
    let ctx = ctx();
    let mut rng = Rng::new(31);
    let bias = MatMul {
        bias: true,
        epilogue: Epilogue::none(),
        ..Default::default()
    };
    check(
        &ctx,
        &mut rng,
        &bias,
        &[&[2, 7, 5], &[5, 9], &[9]],
        &[2, 7, 9],
    );
    check(
        &ctx,
        &mut rng,
        &bias,
        &[&[2, 7, 5], &[5, 9], &[7, 1]],
        &[2, 7, 9],
    );
    check(
        &ctx,
        &mut rng,
        &bias,
        &[&[2, 7, 5], &[5, 9], &[2, 7, 9]],
        &[2, 7, 9],
    );
    check(&ctx, &mut rng, &bias, &[&[6], &[6, 7], &[7]], &[7]);
    for act in [
        Unary::Relu,
        Unary::LeakyRelu { alpha: 0.3 },
        Unary::Clip {
            min: -0.2,
            max: 0.4,
        },
    ] {
        for residual in [
            None,
            Some(Residual::BeforeActivation),
            Some(Residual::AfterActivation),
        ] {
            let op = MatMul {
                bias: true,
                epilogue: Epilogue {
                    activation: Some(act),
                    residual,
                },
                ..Default::default()
            };
            // scalar kernel (K = 6, N = 13), the vec4 one (K = 8, N = 12), its 8 x 8 blocks (N = 16)
            for (k, n) in [(6, 13), (8, 12), (8, 16)] {
                let (a, w, bias, out) = ([3, 10, k], [k, n], [n], [3, 10, n]);
                let mut shapes: Vec<&[usize]> = vec![&a, &w, &bias];
                if residual.is_some() {
                    shapes.push(&out);
                }
                check(&ctx, &mut rng, &op, &shapes, &out);
            }
        }
    }
}

#[test]
fn matmul_with_a_shared_b_matches_cpu_twin() {
    // matmul_sg / matmul_sg4 / matmul_sg2d (8-lane subgroups, 32 rows or more; the 2-D tile
    // of 32 columns where N % 32 == 0 or N >= 128, else 16 columns per lane group where N % 16
    // == 0, else 8; a ragged last column block where N is not a multiple of them; elsewhere
    // the same shapes take matmul_v4, the rows flattened over the batch): a
    // 2-D B for every row of a flattened A, rows not a multiple of the 64 a subgroup covers,
    // several column blocks, ragged ones, bias rows, residuals; and shapes next to it that
    // must not take it (batched B, broadcast A, a bias that is not a row, few rows) - all
    // against the twin.
    let ctx = ctx();
    let mut rng = Rng::new(38);
    let plain = MatMul::default();
    let bias = MatMul {
        bias: true,
        ..Default::default()
    };
    let res = MatMul {
        bias: true,
        epilogue: Epilogue {
            activation: Some(Unary::Relu),
            residual: Some(Residual::AfterActivation),
        },
        ..Default::default()
    };
    // (op, input shapes, expected output shape)
    type Case<'a> = (&'a MatMul, &'a [&'a [usize]], &'a [usize]);
    let cases: [Case; 16] = [
        (&bias, &[&[3, 16, 16], &[16, 32], &[32]], &[3, 16, 32]),
        // sg2d: several row blocks (a last one part-filled), a ragged last column block
        // (N = 132: 4 full blocks and one of 4 columns), many k steps.
        (
            &res,
            &[&[130, 20], &[20, 132], &[132], &[130, 132]],
            &[130, 132],
        ),
        (&plain, &[&[2, 40, 64], &[64, 64]], &[2, 40, 64]),
        (&bias, &[&[200, 36], &[36, 160], &[160]], &[200, 160]),
        (
            &res,
            &[&[100, 32], &[32, 196], &[196], &[100, 196]],
            &[100, 196],
        ),
        (&bias, &[&[70, 16], &[16, 20], &[20]], &[70, 20]),
        (
            &res,
            &[&[100, 32], &[32, 48], &[48], &[100, 48]],
            &[100, 48],
        ),
        (
            &res,
            &[&[2, 3, 24], &[24, 16], &[16], &[2, 3, 16]],
            &[2, 3, 16],
        ),
        (&bias, &[&[2, 5, 128], &[128, 136], &[136]], &[2, 5, 136]),
        (&plain, &[&[7, 4], &[4, 8]], &[7, 8]),
        (&plain, &[&[130, 12], &[12, 24]], &[130, 24]),
        (&res, &[&[9, 12], &[12, 8], &[8], &[9, 8]], &[9, 8]),
        (&plain, &[&[3, 4, 8], &[3, 8, 8]], &[3, 4, 8]),
        (&plain, &[&[1, 4, 8], &[3, 8, 8]], &[3, 4, 8]),
        (&bias, &[&[2, 4, 8], &[8, 8], &[2, 4, 8]], &[2, 4, 8]),
        (&plain, &[&[2, 4, 8], &[8, 12]], &[2, 4, 12]),
    ];
    for (op, shapes, out) in cases {
        check(&ctx, &mut rng, op, shapes, out);
    }
    if ctx.has_subgroups_of_8() {
        // Which kernel: the 2-D tile at N = 64, 196 and 132, 16 columns per lane group at N =
        // 48, 8 at N = 24 and 20.
        for (shapes, kernel) in [
            (&[&[100, 32][..], &[32, 48]][..], "MatMul sg4 "),
            (&[&[130, 12][..], &[12, 24]][..], "MatMul sg "),
            (&[&[100, 32][..], &[32, 196]][..], "MatMul sg2d "),
            (&[&[70, 16][..], &[16, 20]][..], "MatMul sg "),
            (&[&[80, 16][..], &[16, 64]][..], "MatMul sg2d "),
            (&[&[130, 20][..], &[20, 132]][..], "MatMul sg2d "),
        ] {
            let ins: Vec<_> = shapes
                .iter()
                .map(|s| ctx.upload(&rng.tensor(s)).unwrap())
                .collect();
            let out_shape = plain.output_shapes(shapes).unwrap().remove(0);
            let y = ctx.empty(&out_shape, bevrt::tensor::DType::F32).unwrap();
            let refs: Vec<_> = ins.iter().collect();
            let p = plain.prepare(&ctx, &refs, &[&y]).unwrap();
            assert!(
                p.dispatches[0].label.starts_with(kernel),
                "{}",
                p.dispatches[0].label
            );
        }
    }
}

#[test]
fn gemm_alpha_beta_transposes_and_c_broadcast() {
    let ctx = ctx();
    let mut rng = Rng::new(32);
    for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
        let op = Gemm {
            alpha: 0.7,
            beta: -1.3,
            trans_a: ta,
            trans_b: tb,
            c: true,
            epilogue: Epilogue::none(),
        };
        let a: &[usize] = if ta { &[6, 9] } else { &[9, 6] };
        let b: &[usize] = if tb { &[11, 6] } else { &[6, 11] };
        for c in [&[11][..], &[9, 1], &[9, 11], &[1], &[1, 11]] {
            check(&ctx, &mut rng, &op, &[a, b, c], &[9, 11]);
        }
    }
    let plain = Gemm {
        alpha: 2.0,
        ..Default::default()
    };
    check(&ctx, &mut rng, &plain, &[&[5, 3], &[3, 4]], &[5, 4]);
    let relu = Gemm {
        trans_b: true,
        c: true,
        epilogue: Epilogue::act(Unary::Relu),
        ..Default::default()
    };
    check(
        &ctx,
        &mut rng,
        &relu,
        &[&[4, 32], &[10, 32], &[10]],
        &[4, 10],
    );
}

#[test]
fn medium_matmul_is_close_and_bit_identical() {
    let ctx = ctx();
    let mut rng = Rng::new(33);
    let op = MatMul::default();
    let (a, b) = (rng.tensor(&[96, 128]), rng.tensor(&[128, 80]));
    let g = [ctx.upload(&a).unwrap(), ctx.upload(&b).unwrap()];
    let first = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1]]).unwrap()[0])
        .unwrap();
    let second = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1]]).unwrap()[0])
        .unwrap();
    assert_close(
        "96x128x80",
        &first.data,
        &op.cpu(&[&a, &b]).unwrap()[0].data,
        1e-4,
    );
    assert_eq!(first.data, second.data, "bit-identical runs");
}

#[test]
fn bad_calls_are_errors_naming_op_and_tensor() {
    let e = MatMul::default()
        .output_shapes(&[&[3, 4], &[5, 6]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("MatMul") && e.contains("`b`") && e.contains("[5, 6]"),
        "{e}"
    );
    let e = MatMul::default()
        .output_shapes(&[&[2, 3, 4], &[3, 4, 6]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("MatMul") && e.contains("broadcastable"), "{e}");
    let e = MatMul::default()
        .output_shapes(&[&[0, 4], &[4, 6]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("zero-sized"), "{e}");
    let e = MatMul {
        bias: true,
        ..Default::default()
    }
    .output_shapes(&[&[3, 4], &[4, 6], &[3, 6, 1]])
    .unwrap_err()
    .to_string();
    assert!(e.contains("`C`") && e.contains("[3, 6]"), "{e}");
    let e = Gemm::default()
        .output_shapes(&[&[3, 4, 1], &[4, 6]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Gemm") && e.contains("`A`") && e.contains("2-D"),
        "{e}"
    );
    let e = Gemm {
        trans_a: true,
        ..Default::default()
    }
    .output_shapes(&[&[3, 4], &[4, 6]])
    .unwrap_err()
    .to_string();
    assert!(e.contains("Gemm") && e.contains("`B`"), "{e}");
}

#[test]
fn matmul_with_a_constant_b_matches_cpu_twin() {
    // The uniform-B kernels (matmul_ub*, B read back once into uniform blocks; 8-lane
    // subgroups, 32 rows or more): each variant's width (N = 64, 48, 32 and their multiples),
    // N padded within a variant's column block (N = 40, 120), B over several uniform blocks
    // (K = 256 x N = 384: 8 dispatches, the most), rows not a multiple of a subgroup's, bias
    // rows, activations and residuals, a batched A flattened; and N = 16 / 8 and K = 512 x N =
    // 384 (16 blocks), which none takes (matmul_sg) - all against the twin.
    let ctx = ctx();
    let mut rng = Rng::new(39);
    let plain = MatMul {
        const_b: true,
        ..Default::default()
    };
    let bias = MatMul {
        bias: true,
        const_b: true,
        ..Default::default()
    };
    let gelu_res = MatMul {
        bias: true,
        const_b: true,
        epilogue: Epilogue {
            activation: Some(Unary::Gelu),
            residual: Some(Residual::BeforeActivation),
        },
        kernel: None,
    };
    let relu_res = MatMul {
        bias: true,
        const_b: true,
        epilogue: Epilogue {
            activation: Some(Unary::Relu),
            residual: Some(Residual::AfterActivation),
        },
        kernel: None,
    };
    type Case<'a> = (&'a MatMul, &'a [&'a [usize]], &'a [usize]);
    let cases: [Case; 12] = [
        (&bias, &[&[100, 16], &[16, 48], &[48]], &[100, 48]),
        (&bias, &[&[50, 256], &[256, 80], &[80]], &[50, 80]),
        (&bias, &[&[2, 37, 32], &[32, 64], &[64]], &[2, 37, 64]),
        (&plain, &[&[70, 16], &[16, 32]], &[70, 32]),
        (
            &gelu_res,
            &[&[3, 40, 32], &[32, 96], &[96], &[3, 40, 96]],
            &[3, 40, 96],
        ),
        (
            &relu_res,
            &[&[45, 64], &[64, 40], &[40], &[45, 40]],
            &[45, 40],
        ),
        (&bias, &[&[33, 8], &[8, 120], &[120]], &[33, 120]),
        (&bias, &[&[50, 256], &[256, 384], &[384]], &[50, 384]),
        (&bias, &[&[64, 128], &[128, 192], &[192]], &[64, 192]),
        (&bias, &[&[40, 32], &[32, 16], &[16]], &[40, 16]),
        (&plain, &[&[40, 32], &[32, 8]], &[40, 8]),
        (&bias, &[&[40, 512], &[512, 384], &[384]], &[40, 384]),
    ];
    for (i, (op, shapes, out)) in cases.into_iter().enumerate() {
        check(&ctx, &mut rng, op, shapes, out);
        if ctx.has_subgroups_of_8() {
            let inputs: Vec<_> = shapes
                .iter()
                .map(|s| ctx.upload(&rng.tensor(s)).unwrap())
                .collect();
            let outs = [ctx.empty(out, bevrt::tensor::DType::F32).unwrap()];
            let refs: Vec<_> = inputs.iter().collect();
            let prepared = op.prepare(&ctx, &refs, &[&outs[0]]).unwrap();
            // The kernel the product took: uniform-B where the 2-D tile does not fit (N = 48,
            // 80, 40, 120; N = 80 in 2 blocks), matmul_sg2d where it does (N % 32 == 0 or N >=
            // 128, in one uniform block or several); N = 16 / 8: matmul_sg4 / matmul_sg.
            let want = match i {
                0 | 1 | 5 | 6 => "matmul_ub",
                9 => "MatMul sg4 ",
                10 => "MatMul sg ",
                _ => "MatMul sg2d",
            };
            let labels: Vec<&str> = prepared
                .dispatches
                .iter()
                .map(|d| d.label.as_str())
                .collect();
            assert!(
                labels.iter().all(|l| l.contains(want)),
                "{shapes:?}: {labels:?}"
            );
            if i == 1 {
                assert_eq!(prepared.dispatches.len(), 2, "K 256 x N 80 in 2 blocks");
            }
        }
    }
    if ctx.has_subgroups_of_8() {
        // Where both apply, the autotune chooses between the 2-D tile and the uniform-B
        // kernels (`Op::variants`, the tile first): each forced variant takes its kernel and
        // matches the twin. N = 48 (no tile), a fed B, 4 rows (gemv) offer no choice.
        for shapes in [
            &[&[100, 16][..], &[16, 64], &[64]][..],
            &[&[64, 128][..], &[128, 192], &[192]],
        ] {
            let (_, ops) = bias.variants(&ctx, shapes).expect("a choice");
            let names: Vec<&str> = ops.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["Sg2d", "UniformB"], "{shapes:?}");
            for ((_, op), want) in ops.iter().zip(["MatMul sg2d", "matmul_ub"]) {
                let out = op.output_shapes(shapes).unwrap().remove(0);
                check(&ctx, &mut rng, op.as_ref(), shapes, &out);
                let inputs: Vec<_> = shapes
                    .iter()
                    .map(|s| ctx.upload(&rng.tensor(s)).unwrap())
                    .collect();
                let y = ctx.empty(&out, bevrt::tensor::DType::F32).unwrap();
                let refs: Vec<_> = inputs.iter().collect();
                let p = op.prepare(&ctx, &refs, &[&y]).unwrap();
                assert!(
                    p.dispatches.iter().all(|d| d.label.contains(want)),
                    "{shapes:?}: {}",
                    p.dispatches[0].label
                );
            }
        }
        let fed = MatMul {
            bias: true,
            ..Default::default()
        };
        for (op, shapes) in [
            (&bias, &[&[100, 16][..], &[16, 48], &[48]][..]),
            (&fed, &[&[100, 16][..], &[16, 64], &[64]]),
            (&bias, &[&[4, 16][..], &[16, 64], &[64]]),
        ] {
            assert!(op.variants(&ctx, shapes).is_none(), "{shapes:?}");
        }
    }
}

#[test]
fn few_rows_take_matmul_gemv_and_match_the_twin() {
    // matmul_gemv (4 rows or fewer of a shared B, 1, 2 or 4 rows per subgroup, the fewest
    // that cover them; K split over the 8 lanes of a subgroup, a last 4-k step past K where
    // K / 4 is not a multiple of 8): a classifier's Linear on one image (1 x 1284 x 1000, bias
    // row) and on 4, 3 rows (one clamped), a batch of rows over batches, a residual and an
    // activation, a constant B, a Gemm with a bias row; a bias column (bound as vec4s: a
    // column of 3 is too short) and 5 rows take another kernel. Against the twin, each run
    // twice bit-identical.
    let ctx = ctx();
    let mut rng = Rng::new(52);
    let bias = with_bias(false, Epilogue::none());
    let res = with_bias(false, relu_res(Residual::AfterActivation));
    let const_b = with_bias(true, Epilogue::none());
    let gemm = Gemm {
        c: true,
        epilogue: Epilogue::act(Unary::Relu),
        ..Default::default()
    };
    type Case<'a> = (&'a dyn Op, &'a [&'a [usize]], &'a [usize], &'a str);
    let cases: [Case; 9] = [
        (
            &bias,
            &[&[3, 64], &[64, 40], &[40]],
            &[3, 40],
            "MatMul gemv4 ",
        ),
        (
            &const_b,
            &[&[4, 1280], &[1280, 100], &[100]],
            &[4, 100],
            "MatMul gemv4 ",
        ),
        (
            &bias,
            &[&[1, 1284], &[1284, 1000], &[1000]],
            &[1, 1000],
            "MatMul gemv1 ",
        ),
        (
            &bias,
            &[&[2, 2, 36], &[36, 12], &[12]],
            &[2, 2, 12],
            "MatMul gemv4 ",
        ),
        (
            &bias,
            &[&[3, 64], &[64, 20], &[3, 1]],
            &[3, 20],
            "MatMul 3x20x64 ",
        ),
        (
            &res,
            &[&[2, 100], &[100, 44], &[44], &[2, 44]],
            &[2, 44],
            "MatMul gemv2 ",
        ),
        (
            &const_b,
            &[&[1, 576], &[576, 1024], &[1024]],
            &[1, 1024],
            "MatMul gemv1 ",
        ),
        (
            &gemm,
            &[&[2, 40], &[40, 16], &[16]],
            &[2, 16],
            "MatMul gemv2 ",
        ),
        (
            &bias,
            &[&[5, 64], &[64, 20], &[20]],
            &[5, 20],
            "MatMul 5x20x64",
        ),
    ];
    for (op, shapes, out, kernel) in cases {
        check_kernel(&ctx, &mut rng, op, (shapes, out), kernel);
    }
}

#[test]
fn matmul_with_a_bias_column_matches_cpu_twin() {
    // A bias of one value per row (C [M, 1]: a conv computed as W P, a Gemm's column C): on
    // matmul_sg / sg4 / sg2d its HAS_C 2 (one product of 32 rows or more, N % 8 == 0), with a residual
    // and activation; elsewhere (a batch, few rows, N % 8 != 0) the general kernels; a constant
    // B keeps the column (the uniform-B kernels add rows only). Against the twin.
    let ctx = ctx();
    let mut rng = Rng::new(44);
    let bias = with_bias(false, Epilogue::none());
    let res = with_bias(false, relu_res(Residual::BeforeActivation));
    let const_b = with_bias(true, Epilogue::none());
    type Case<'a> = (&'a MatMul, &'a [&'a [usize]], &'a [usize], &'a str);
    let cases: [Case; 7] = [
        (
            &bias,
            &[&[64, 20], &[20, 48], &[64, 1]],
            &[64, 48],
            "MatMul sg4 ",
        ),
        (
            &bias,
            &[&[40, 12], &[12, 24], &[40, 1]],
            &[40, 24],
            "MatMul sg ",
        ),
        (
            &res,
            &[&[96, 36], &[36, 32], &[96, 1], &[96, 32]],
            &[96, 32],
            "MatMul sg2d ",
        ),
        (
            &res,
            &[&[72, 20], &[20, 136], &[72, 1], &[72, 136]],
            &[72, 136],
            "MatMul sg2d ",
        ),
        (
            &const_b,
            &[&[48, 16], &[16, 64], &[48, 1]],
            &[48, 64],
            "MatMul sg2d ",
        ),
        (
            &bias,
            &[&[2, 40, 8], &[8, 16], &[40, 1]],
            &[2, 40, 16],
            "MatMul ",
        ),
        (&bias, &[&[12, 8], &[8, 12], &[12, 1]], &[12, 12], "MatMul "),
    ];
    for (op, shapes, out, kernel) in cases {
        let label = check_kernel(&ctx, &mut rng, op, (shapes, out), kernel);
        if ctx.has_subgroups_of_8() {
            assert!(kernel != "MatMul " || !label.contains("sg"), "{label}");
        }
    }
}
