//! conv2d: every kernel variant against the CPU twin over many shapes and attributes.
mod common;
use bevrt::internals::ops::conv::{Conv2d, ConvKernel, Epilogue, Residual};
use bevrt::internals::ops::elementwise::Unary;
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

/// One case: x shape, weight shape, and the op.
struct Case {
    x: [usize; 4],
    w: [usize; 4],
    op: Conv2d,
}

fn case(x: [usize; 4], w: [usize; 4], op: Conv2d) -> Case {
    Case { x, w, op }
}

fn conv(stride: usize, dil: usize, pads: [usize; 4], groups: usize, bias: bool) -> Conv2d {
    Conv2d {
        stride: [stride, stride],
        dilation: [dil, dil],
        pads,
        groups,
        bias,
        ..Default::default()
    }
}

/// Runs `op` on the GPU with each listed kernel and compares with the CPU twin.
fn check(
    ctx: &bevrt::internals::gpu::Context,
    rng: &mut Rng,
    c: &Case,
    kernels: &[Option<ConvKernel>],
) {
    let x = rng.tensor(&c.x);
    let w = rng.tensor(&c.w);
    let mut inputs: Vec<Tensor> = vec![x, w];
    if c.op.bias {
        inputs.push(rng.tensor(&[c.w[0]]));
    }
    if c.op.epilogue.residual.is_some() {
        let probe = Conv2d {
            bias: false,
            epilogue: Epilogue::none(),
            ..c.op.clone()
        };
        let s = probe.output_shapes(&[&c.x, &c.w]).unwrap().remove(0);
        inputs.push(rng.tensor(&s));
    }
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let want = c.op.cpu(&refs).unwrap().remove(0);
    let gpu: Vec<_> = inputs.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let grefs: Vec<_> = gpu.iter().collect();
    for &k in kernels {
        let op = Conv2d {
            kernel: k,
            ..c.op.clone()
        };
        let got = ctx.download(&run(ctx, &op, &grefs).unwrap()[0]).unwrap();
        assert_eq!(got.shape, want.shape);
        assert_close(
            &format!(
                "{:?} x{:?} w{:?} {:?}",
                op.kernel_on(ctx, &c.x, &c.w),
                c.x,
                c.w,
                c.op
            ),
            &got.data,
            &want.data,
            1e-4,
        );
    }
}

#[test]
fn dense_convs_match_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(10);
    let all = [
        Some(ConvKernel::Direct),
        Some(ConvKernel::Tiled),
        Some(ConvKernel::Row8),
        None,
    ];
    let cases = [
        // stride 2 on vec4 rows: the k3s2 kernel (odd height, bottom/right pads 1 and 0)
        case(
            [2, 6, 13, 24],
            [7, 6, 3, 3],
            conv(2, 1, [1, 1, 1, 1], 1, true),
        ),
        case(
            [1, 5, 9, 16],
            [8, 5, 3, 3],
            conv(2, 1, [1, 1, 0, 0], 1, false),
        ),
        case(
            [1, 3, 7, 13],
            [5, 3, 3, 3],
            conv(1, 1, [1, 1, 1, 1], 1, true),
        ),
        case([2, 4, 1, 1], [6, 4, 1, 1], conv(1, 1, [0; 4], 1, false)),
        case(
            [1, 5, 9, 11],
            [8, 5, 3, 3],
            conv(2, 1, [1, 1, 1, 1], 1, true),
        ),
        case(
            [1, 3, 10, 7],
            [4, 3, 3, 3],
            conv(1, 2, [2, 2, 2, 2], 1, true),
        ),
        case(
            [1, 2, 6, 9],
            [3, 2, 2, 3],
            conv(1, 1, [0, 2, 1, 0], 1, true),
        ),
        case([1, 6, 8, 8], [7, 6, 1, 1], conv(1, 1, [0; 4], 1, true)),
        case(
            [1, 3, 12, 17],
            [9, 3, 5, 5],
            conv(2, 1, [2, 1, 2, 3], 1, false),
        ),
        case([1, 4, 3, 3], [4, 4, 3, 3], conv(1, 1, [0; 4], 1, true)),
        case(
            [1, 3, 15, 15],
            [2, 3, 7, 7],
            conv(3, 1, [3, 3, 3, 3], 1, true),
        ),
        // W % 4 == 0: the row8 and 3x3 kernels (odd heights, Cout not a multiple of 4, edges).
        case(
            [1, 3, 7, 12],
            [5, 3, 3, 3],
            conv(1, 1, [1, 1, 1, 1], 1, true),
        ),
        case(
            [2, 4, 1, 4],
            [6, 4, 3, 3],
            conv(1, 1, [1, 1, 1, 1], 1, true),
        ),
        case(
            [1, 2, 9, 20],
            [9, 2, 3, 3],
            conv(1, 1, [0, 1, 2, 3], 1, false),
        ),
        case(
            [1, 3, 6, 8],
            [4, 3, 5, 5],
            conv(1, 1, [2, 2, 2, 2], 1, true),
        ),
        case(
            [1, 3, 6, 8],
            [4, 3, 2, 4],
            conv(1, 1, [0, 3, 1, 0], 1, true),
        ),
        case([1, 5, 4, 16], [7, 5, 1, 1], conv(1, 1, [0; 4], 1, true)),
        case(
            [1, 3, 5, 8],
            [4, 3, 3, 3],
            conv(1, 1, [0, 0, 0, 0], 1, true),
        ),
        // Maps of fewer pixel units than lanes (deep levels of small inputs): the tiled kernel
        // puts 8 / 4 channel blocks in a workgroup (the last group part empty).
        case(
            [2, 20, 2, 2],
            [24, 20, 3, 3],
            Conv2d {
                epilogue: Epilogue {
                    activation: Some(Unary::Relu),
                    residual: Some(Residual::AfterActivation),
                },
                ..conv(1, 1, [1, 1, 1, 1], 1, true)
            },
        ),
        case(
            [1, 8, 4, 4],
            [30, 8, 3, 3],
            conv(1, 1, [1, 1, 1, 1], 1, false),
        ),
        case(
            [1, 7, 3, 3],
            [13, 7, 3, 3],
            conv(2, 1, [1, 1, 1, 1], 1, true),
        ),
        Case {
            x: [1, 2, 5, 6],
            w: [4, 2, 3, 1],
            op: Conv2d {
                stride: [2, 1],
                dilation: [1, 3],
                pads: [1, 0, 0, 2],
                bias: true,
                ..Default::default()
            },
        },
    ];
    for c in &cases {
        check(&ctx, &mut rng, c, &all);
    }
}

#[test]
fn grouped_and_depthwise_convs_match_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(11);
    let all = [Some(ConvKernel::Direct), None];
    let cases = [
        case(
            [1, 4, 7, 13],
            [6, 2, 3, 3],
            conv(1, 1, [1, 1, 1, 1], 2, true),
        ),
        case(
            [2, 8, 9, 10],
            [8, 1, 3, 3],
            conv(1, 1, [1, 1, 1, 1], 8, true),
        ),
        case(
            [1, 6, 11, 9],
            [6, 1, 3, 3],
            conv(2, 1, [1, 1, 1, 1], 6, false),
        ),
        case(
            [1, 3, 8, 8],
            [6, 1, 5, 5],
            conv(1, 2, [4, 4, 4, 4], 3, true),
        ),
        case([1, 4, 1, 1], [4, 1, 1, 1], conv(1, 1, [0; 4], 4, true)),
    ];
    for c in &cases {
        check(&ctx, &mut rng, c, &all);
    }
}

/// The generated grouped kernels (`Dw`: conv_gen::DW_VARIANTS) against the CPU twin, the
/// direct kernel and the grouped kernel they replace: every table entry (3x3 / 5x5 / 7x7,
/// stride 2, dilation 2; vec4 loads and stores, vec4 loads and scalar stores, scalar loads and
/// stores), widths that are no multiple of the 16-pixel
/// block, heights no multiple of the row block, asymmetric pads, N = 2, groups = C, groups =
/// C / 8 (8 channels per group), a channel multiplier, every epilogue, and channel runs split
/// over several uniform blocks.
#[test]
fn generated_grouped_kernels_match_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(17);
    let relu = Epilogue::act(Unary::Relu);
    let with = |op: Conv2d, epilogue: Epilogue| Conv2d { epilogue, ..op };
    let cases = [
        // 3x3, stride 1: OW 20 (vec4 stores), pads top 0 / bottom 2, right 1.
        case(
            [1, 8, 9, 20],
            [8, 1, 3, 3],
            with(conv(1, 1, [0, 1, 2, 1], 8, true), relu),
        ),
        // OW 14 (scalar stores): right pad 3.
        case(
            [2, 5, 7, 12],
            [5, 1, 3, 3],
            conv(1, 1, [1, 1, 1, 3], 5, true),
        ),
        // stride 2: OW 12 (vec4) and 14 (scalar).
        case(
            [2, 6, 11, 24],
            [6, 1, 3, 3],
            with(conv(2, 1, [1; 4], 6, true), relu),
        ),
        case([1, 7, 28, 28], [7, 1, 3, 3], conv(2, 1, [1; 4], 7, false)),
        // 5x5, strides 1 and 2, both store widths.
        case(
            [1, 5, 13, 20],
            [5, 1, 5, 5],
            with(conv(1, 1, [2; 4], 5, true), relu),
        ),
        case(
            [1, 3, 6, 12],
            [3, 1, 5, 5],
            conv(1, 1, [2, 2, 1, 4], 3, true),
        ),
        case([1, 4, 9, 16], [4, 1, 5, 5], conv(2, 1, [2; 4], 4, true)),
        case([1, 4, 10, 28], [4, 1, 5, 5], conv(2, 1, [2; 4], 4, true)),
        // 7x7 (ConvNeXt), vec4 and scalar stores.
        case(
            [1, 6, 10, 28],
            [6, 1, 7, 7],
            with(conv(1, 1, [3; 4], 6, true), relu),
        ),
        case(
            [1, 3, 7, 8],
            [3, 1, 7, 7],
            conv(1, 1, [3, 3, 3, 1], 3, true),
        ),
        // dilation 2 (3x3 and 5x5), vec4 and scalar stores.
        case(
            [1, 4, 12, 20],
            [4, 1, 3, 3],
            with(conv(1, 2, [2; 4], 4, true), relu),
        ),
        case(
            [1, 4, 9, 12],
            [4, 1, 3, 3],
            conv(1, 2, [2, 2, 2, 0], 4, false),
        ),
        case([1, 3, 12, 24], [3, 1, 5, 5], conv(1, 2, [4; 4], 3, true)),
        case(
            [1, 3, 12, 8],
            [3, 1, 5, 5],
            conv(1, 2, [4, 4, 4, 2], 3, true),
        ),
        // groups = C / 8 (8 input and output channels per group), and a channel multiplier.
        case(
            [1, 32, 9, 20],
            [32, 8, 3, 3],
            with(conv(1, 1, [1; 4], 4, true), relu),
        ),
        case([1, 16, 8, 16], [16, 8, 3, 3], conv(2, 1, [1; 4], 2, true)),
        case([1, 4, 6, 8], [8, 1, 3, 3], conv(1, 1, [1; 4], 4, true)),
        // Scalar input rows (W % 4 != 0: the 7- and 14-wide maps of the zoo's nets), every
        // kernel size, stride 2, dilation 2, groups = C / 8.
        case(
            [2, 6, 9, 14],
            [6, 1, 3, 3],
            with(conv(1, 1, [1, 1, 0, 2], 6, true), relu),
        ),
        case([1, 5, 14, 14], [5, 1, 3, 3], conv(2, 1, [1; 4], 5, true)),
        case(
            [1, 4, 7, 7],
            [4, 1, 5, 5],
            with(conv(1, 1, [2; 4], 4, true), relu),
        ),
        case([1, 4, 13, 13], [4, 1, 5, 5], conv(2, 1, [2; 4], 4, false)),
        case([1, 3, 7, 7], [3, 1, 7, 7], conv(1, 1, [3; 4], 3, true)),
        case([1, 3, 11, 11], [3, 1, 3, 3], conv(1, 2, [2; 4], 3, true)),
        case(
            [1, 2, 10, 9],
            [2, 1, 5, 5],
            conv(1, 2, [4, 4, 3, 4], 2, true),
        ),
        case([1, 16, 6, 10], [16, 8, 3, 3], conv(1, 1, [1; 4], 2, true)),
        // 320 channels of 7x7 (13 weight vec4s each): two uniform blocks.
        case(
            [1, 320, 5, 8],
            [320, 1, 7, 7],
            conv(1, 1, [3; 4], 320, true),
        ),
    ];
    for c in &cases {
        assert_eq!(
            c.op.kernel_on(&ctx, &c.x, &c.w),
            ConvKernel::Dw,
            "x{:?} w{:?} {:?}",
            c.x,
            c.w,
            c.op
        );
        check(
            &ctx,
            &mut rng,
            c,
            &[None, Some(ConvKernel::Direct), Some(ConvKernel::Grouped)],
        );
    }
    // Shapes the generated kernels do not take fall back to the grouped kernel: a left pad
    // that is not "same", a non-square kernel, a stride without a table entry.
    let fallbacks = [
        case(
            [1, 4, 6, 8],
            [4, 1, 3, 3],
            conv(1, 1, [1, 0, 1, 2], 4, true),
        ),
        case(
            [1, 4, 6, 9],
            [4, 1, 3, 5],
            conv(1, 1, [1, 2, 1, 2], 4, true),
        ),
        case([1, 4, 9, 12], [4, 1, 3, 3], conv(3, 1, [1; 4], 4, true)),
    ];
    for c in &fallbacks {
        assert_eq!(c.op.kernel_on(&ctx, &c.x, &c.w), ConvKernel::Grouped);
        check(&ctx, &mut rng, c, &[None]);
    }
    // Every epilogue on the generated kernel, both store widths.
    let combos = [
        (Some(Unary::Relu), Some(Residual::BeforeActivation)),
        (
            Some(Unary::LeakyRelu { alpha: 0.2 }),
            Some(Residual::AfterActivation),
        ),
        (
            Some(Unary::Clip {
                min: -0.5,
                max: 0.7,
            }),
            None,
        ),
        (None, Some(Residual::AfterActivation)),
    ];
    for (activation, residual) in combos {
        let epilogue = Epilogue {
            activation,
            residual,
        };
        for x in [[1, 8, 7, 16], [1, 8, 7, 12], [1, 8, 5, 9]] {
            let c = Case {
                x,
                w: [8, 1, 3, 3],
                op: with(conv(1, 1, [1, 1, 1, 3], 8, true), epilogue),
            };
            assert_eq!(c.op.kernel_on(&ctx, &c.x, &c.w), ConvKernel::Dw);
            check(&ctx, &mut rng, &c, &[None]);
        }
    }
}

#[test]
fn fused_epilogues_match_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(12);
    // A covering subset of activation x residual order (every pipeline compile costs on lavapipe).
    let combos = [
        (None, None),
        (Some(Unary::Relu), Some(Residual::BeforeActivation)),
        (
            Some(Unary::LeakyRelu { alpha: 0.2 }),
            Some(Residual::AfterActivation),
        ),
        (
            Some(Unary::Clip {
                min: -0.5,
                max: 0.7,
            }),
            None,
        ),
        (Some(Unary::Relu), None),
        (None, Some(Residual::AfterActivation)),
    ];
    for (i, (activation, residual)) in combos.into_iter().enumerate() {
        let epilogue = Epilogue {
            activation,
            residual,
        };
        let dense = Conv2d {
            pads: [1, 1, 1, 1],
            bias: i % 2 == 0,
            epilogue,
            ..Default::default()
        };
        // Tiled (W % 4 != 0) and the 3x3 kernel (W % 4 == 0), each against the CPU twin.
        check(
            &ctx,
            &mut rng,
            &case([1, 3, 6, 7], [5, 3, 3, 3], dense.clone()),
            &[None],
        );
        check(
            &ctx,
            &mut rng,
            &case([1, 3, 5, 8], [5, 3, 3, 3], dense),
            &[None],
        );
        let dw = Conv2d {
            pads: [1, 1, 1, 1],
            groups: 4,
            bias: true,
            epilogue,
            ..Default::default()
        };
        check(
            &ctx,
            &mut rng,
            &case([1, 4, 5, 6], [4, 1, 3, 3], dw),
            &[None],
        );
    }
    // The direct and row8 kernels share the epilogue code; one fused case each.
    let epilogue = Epilogue {
        activation: Some(Unary::Relu),
        residual: Some(Residual::BeforeActivation),
    };
    let op = Conv2d {
        pads: [1, 1, 1, 1],
        bias: true,
        epilogue,
        ..Default::default()
    };
    check(
        &ctx,
        &mut rng,
        &Case {
            x: [1, 3, 5, 8],
            w: [4, 3, 3, 3],
            op,
        },
        &[Some(ConvKernel::Direct), Some(ConvKernel::Row8)],
    );
}

#[test]
fn medium_conv_is_close_and_bit_identical_across_runs() {
    let ctx = ctx();
    let mut rng = Rng::new(13);
    let (xs, ws) = ([1, 16, 33, 48], [16, 16, 3, 3]);
    let op = Conv2d {
        pads: [1, 1, 1, 1],
        bias: true,
        epilogue: Epilogue::act(Unary::Relu),
        ..Default::default()
    };
    let (x, w, b) = (rng.tensor(&xs), rng.tensor(&ws), rng.tensor(&[16]));
    let want = op.cpu(&[&x, &w, &b]).unwrap().remove(0);
    let g = [
        ctx.upload(&x).unwrap(),
        ctx.upload(&w).unwrap(),
        ctx.upload(&b).unwrap(),
    ];
    let first = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1], &g[2]]).unwrap()[0])
        .unwrap();
    let second = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1], &g[2]]).unwrap()[0])
        .unwrap();
    assert_eq!(op.kernel_for(&xs, &ws), ConvKernel::K3);
    let s2 = Conv2d {
        stride: [2, 2],
        ..op.clone()
    };
    assert_eq!(s2.kernel_for(&xs, &ws), ConvKernel::K3s2);
    assert_close("medium conv", &first.data, &want.data, 1e-4);
    assert_eq!(first.data, second.data, "bit-identical runs");
}

#[test]
fn subgroup_k3_matches_cpu_twin_and_plain_k3() {
    // conv2d_k3sg(16, 8): 8 lanes = 2 pixel groups of 32 (16; 8 on rows up to 16 wide) x 4
    // blocks of 4 output channels; conv2d_k3sg_l2: 4 pixel groups of 16 x 2 blocks.
    // Shapes cover partial pixel units (W 4..340), partial lane groups (Cout 1, 6, 20, 36), odd heights,
    // batches, Cin chunks (200 channels x 4 blocks x 9 taps > 4,091 slots) and both residuals.
    let ctx = ctx();
    let mut rng = Rng::new(21);
    let relu = Some(Unary::Relu);
    for (x, w, residual) in [
        ([1, 1, 1, 4], [1, 1, 3, 3], None),
        ([1, 3, 7, 12], [6, 3, 3, 3], None),
        (
            [2, 16, 9, 52],
            [20, 16, 3, 3],
            Some(Residual::BeforeActivation),
        ),
        (
            [1, 8, 5, 100],
            [36, 8, 3, 3],
            Some(Residual::AfterActivation),
        ),
        ([4, 10, 16, 48], [16, 10, 3, 3], None),
        ([4, 20, 8, 16], [24, 20, 3, 3], None),
        ([1, 200, 3, 20], [8, 200, 3, 3], None),
        (
            [1, 200, 6, 8],
            [5, 200, 3, 3],
            Some(Residual::BeforeActivation),
        ),
    ] {
        let op = Conv2d {
            pads: [1, 1, 1, 1],
            bias: true,
            epilogue: Epilogue {
                activation: relu,
                residual,
            },
            ..Default::default()
        };
        if ctx.has_subgroups_of_8() {
            assert_eq!(
                op.kernel_on(&ctx, &x, &w),
                ConvKernel::K3sg,
                "x{x:?} w{w:?}"
            );
        }
        check(
            &ctx,
            &mut rng,
            &Case { x, w, op },
            &[
                Some(ConvKernel::K3sg),
                Some(ConvKernel::K3sgL2),
                Some(ConvKernel::K3),
            ],
        );
    }
}

#[test]
fn subgroup_1x1_matches_cpu_twin_and_row8() {
    // conv2d_k1sg: 2 rows x 2 x 16 pixels x 4 blocks per subgroup, no padding; partial units,
    // partial lane groups, Cin chunks (1,200 channels x 4 blocks > 4,091 slots), residuals.
    let ctx = ctx();
    let mut rng = Rng::new(23);
    for (x, w, residual) in [
        ([1, 1, 1, 4], [1, 1, 1, 1], None),
        ([1, 32, 7, 36], [16, 32, 1, 1], None),
        (
            [2, 10, 5, 64],
            [20, 10, 1, 1],
            Some(Residual::BeforeActivation),
        ),
        (
            [1, 8, 3, 12],
            [36, 8, 1, 1],
            Some(Residual::AfterActivation),
        ),
        ([1, 1200, 2, 8], [6, 1200, 1, 1], None),
    ] {
        let op = Conv2d {
            bias: true,
            epilogue: Epilogue {
                activation: Some(Unary::Relu),
                residual,
            },
            ..Default::default()
        };
        if ctx.has_subgroups_of_8() {
            assert_eq!(
                op.kernel_on(&ctx, &x, &w),
                ConvKernel::K1sg,
                "x{x:?} w{w:?}"
            );
        }
        check(
            &ctx,
            &mut rng,
            &Case { x, w, op },
            &[Some(ConvKernel::K1sg), Some(ConvKernel::Row8)],
        );
    }
}

#[test]
fn subgroup_k3_stride2_matches_cpu_twin_and_plain_k3s2() {
    // conv2d_k3s2sg(8): 2 rows x 2 x 16 (8 on outputs up to 16 wide) output pixels x 4 blocks
    // per subgroup, stride 2; odd and even input sizes, pads 1/1 and 1/0 (the "same" and
    // PyTorch-style downscales), Cin chunks.
    let ctx = ctx();
    let mut rng = Rng::new(22);
    for (x, w, pads) in [
        ([1, 1, 2, 8], [1, 1, 3, 3], [1, 1, 1, 1]),
        ([1, 3, 7, 16], [6, 3, 3, 3], [1, 1, 1, 1]),
        ([2, 16, 9, 64], [20, 16, 3, 3], [1, 1, 0, 0]),
        ([4, 12, 16, 32], [24, 12, 3, 3], [1, 1, 1, 1]),
        ([1, 8, 5, 104], [36, 8, 3, 3], [1, 1, 1, 1]),
        ([1, 200, 6, 24], [8, 200, 3, 3], [1, 1, 1, 1]),
    ] {
        let op = Conv2d {
            stride: [2, 2],
            pads,
            bias: true,
            epilogue: Epilogue::act(Unary::Relu),
            ..Default::default()
        };
        if ctx.has_subgroups_of_8() {
            assert_eq!(
                op.kernel_on(&ctx, &x, &w),
                ConvKernel::K3s2sg,
                "x{x:?} w{w:?}"
            );
        }
        check(
            &ctx,
            &mut rng,
            &Case { x, w, op },
            &[Some(ConvKernel::K3s2sg), Some(ConvKernel::K3s2)],
        );
    }
}

#[test]
fn input_channels_split_over_chunks_accumulate() {
    // 3x3 weights of one 4-channel block over 1,000 (520) input channels take 9,000 (4,680) of the
    // 4,091 uniform vec4 slots: Cin is split into 3 (2) chunks whose partial sums ping-pong
    // through the residual binding. A residual after the activation is added by one more
    // dispatch after the last chunk (520, and 256 channels on the subgroup kernel, whose 4
    // blocks a lane group covers need 9,216 slots: a U-Net's deep fusion conv + skip); every
    // variant must match the twin.
    let ctx = ctx();
    let mut rng = Rng::new(15);
    for (cin, stride, residual) in [
        (1000, 1, None),
        (520, 1, Some(Residual::BeforeActivation)),
        (520, 2, None),
        (520, 1, Some(Residual::AfterActivation)),
        (256, 1, Some(Residual::AfterActivation)),
    ] {
        let op = Conv2d {
            stride: [stride, stride],
            pads: [1, 1, 1, 1],
            bias: true,
            epilogue: Epilogue {
                activation: Some(Unary::Relu),
                residual,
            },
            ..Default::default()
        };
        let (xs, ws) = ([1, cin, 5, 16], [6, cin, 3, 3]);
        let want_kernel = match stride {
            1 => ConvKernel::K3,
            _ => ConvKernel::K3s2,
        };
        assert_eq!(
            op.kernel_for(&xs, &ws),
            want_kernel,
            "cin {cin} {residual:?}"
        );
        check(
            &ctx,
            &mut rng,
            &Case { x: xs, w: ws, op },
            &[None, Some(ConvKernel::Row8)],
        );
    }
}

#[test]
fn weights_split_over_several_uniform_blocks() {
    // 120 input channels: 3x3 weights of one 4-channel block take 1,080 of the 4,092 vec4 slots,
    // so 20 output channels need two dispatches.
    let ctx = ctx();
    let mut rng = Rng::new(14);
    let op = conv(1, 1, [1, 1, 1, 1], 1, true);
    let all = [Some(ConvKernel::Row8), None];
    check(
        &ctx,
        &mut rng,
        &Case {
            x: [1, 120, 3, 8],
            w: [20, 120, 3, 3],
            op,
        },
        &all,
    );
}

/// The labels of the dispatches `c.op` prepares (a bias and a residual where it has them).
fn dispatch_labels(ctx: &bevrt::internals::gpu::Context, rng: &mut Rng, c: &Case) -> Vec<String> {
    let mut inputs = vec![
        ctx.upload(&rng.tensor(&c.x)).unwrap(),
        ctx.upload(&rng.tensor(&c.w)).unwrap(),
    ];
    if c.op.bias {
        inputs.push(ctx.upload(&rng.tensor(&[c.w[0]])).unwrap());
    }
    let probe = Conv2d {
        bias: false,
        epilogue: Epilogue::none(),
        ..c.op.clone()
    };
    let out = probe.output_shapes(&[&c.x, &c.w]).unwrap().remove(0);
    if c.op.epilogue.residual.is_some() {
        inputs.push(ctx.upload(&rng.tensor(&out)).unwrap());
    }
    let y = ctx.empty(&out, bevrt::tensor::DType::F32).unwrap();
    let refs: Vec<_> = inputs.iter().collect();
    let prepared = c.op.prepare(ctx, &refs, &[&y]).unwrap();
    prepared
        .dispatches
        .iter()
        .map(|d| d.label.clone())
        .collect()
}

#[test]
fn deep_level_weights_split_into_equal_blocks_match_cpu_twin() {
    // Output channels whose weights need several 64 KiB uniform blocks run one dispatch per
    // block, the blocks of equal size: deep-level shapes (fuse 256 -> 64 at 16x32, a stride-2
    // 128 -> 128, a 1x1 512 -> 256), blocks that do not divide evenly, Cin chunks (each
    // chunk's blocks) and a residual through the chunks, before or after the activation.
    let ctx = ctx();
    let mut rng = Rng::new(31);
    let relu = Some(Unary::Relu);
    let before = Some(Residual::BeforeActivation);
    let after = Some(Residual::AfterActivation);
    use ConvKernel::{K1sg, K3s2sg, K3sg, K3};
    for (x, w, stride, residual, kernel, dispatches) in [
        // K3: 256 x 9 vec4s per 4-channel block, 1 block per dispatch: 16.
        ([1, 256, 16, 32], [64, 256, 3, 3], 1, before, K3, 16),
        // K3sg: Cin in 3 chunks of 86, 4 blocks per dispatch: 4 per chunk, then the ReLU.
        ([1, 256, 16, 32], [64, 256, 3, 3], 1, before, K3sg, 13),
        // The same with the skip added after the activation (the shipped fuse.2): the chunks,
        // the ReLU, one Add.
        ([1, 256, 16, 32], [64, 256, 3, 3], 1, after, K3sg, 14),
        // K3: at most 3 blocks per dispatch, 19 blocks: 7 of 3, 3, 3, 3, 3, 3, 1.
        ([2, 120, 5, 16], [76, 120, 3, 3], 1, None, K3, 7),
        // K3sg (8 pixels per lane at OW 16): 2 chunks of 60, 11 blocks in 3 of 4, 4, 3 each,
        // then the ReLU.
        ([2, 120, 5, 16], [44, 120, 3, 3], 1, None, K3sg, 7),
        // K3s2sg at OW 16: 2 chunks of 64, 32 blocks in 8 per chunk, then the ReLU.
        ([1, 128, 16, 32], [128, 128, 3, 3], 2, None, K3s2sg, 17),
        // K1sg: one chunk, 64 blocks in 16.
        ([1, 512, 4, 8], [256, 512, 1, 1], 1, None, K1sg, 16),
    ] {
        let pads = if w[2] == 1 { [0; 4] } else { [1; 4] };
        let subgroup = matches!(kernel, K3sg | K3s2sg | K1sg);
        if subgroup && !ctx.has_subgroups_of_8() {
            continue;
        }
        let op = Conv2d {
            stride: [stride, stride],
            pads,
            bias: true,
            kernel: Some(kernel),
            epilogue: Epilogue {
                activation: relu,
                residual,
            },
            ..Default::default()
        };
        let c = Case { x, w, op };
        check(&ctx, &mut rng, &c, &[Some(kernel)]);
        let labels = dispatch_labels(&ctx, &mut rng, &c);
        assert_eq!(
            labels.len(),
            dispatches,
            "{kernel:?} x{x:?} w{w:?}: {labels:?}"
        );
    }
}

#[test]
fn narrow_maps_run_widened_on_the_vec4_kernels() {
    // W or OW % 4 != 0 (the 14- and 7-wide maps of 224-pixel nets, 28 -> 14 at stride 2, tiny
    // maps): the input is padded with zero columns to a vec4 width, a k3 kernel computes a
    // few columns more, the conv's own are copied out. Residuals (padded too), Cin chunks,
    // batches.
    let ctx = ctx();
    let mut rng = Rng::new(37);
    let relu = Some(Unary::Relu);
    let before = Some(Residual::BeforeActivation);
    let after = Some(Residual::AfterActivation);
    // (x, w, stride, residual, path): convs under 4 MFLOP keep the tiled kernel (no copies);
    // on adapters with 8-lane subgroups a deep layer (weights in more than 4 uniform blocks,
    // fewer than 256 pixels) takes the im2col product instead (`Conv2d::im2col_pays`).
    let (widened, im2col, tiled) = ("widened", "im2col", "tiled");
    let mut tuned = 0;
    for (x, w, stride, residual, path) in [
        ([1, 256, 14, 14], [256, 256, 3, 3], 1, after, im2col),
        ([1, 64, 14, 14], [64, 64, 3, 3], 1, after, widened),
        ([2, 64, 7, 7], [48, 64, 3, 3], 1, before, widened),
        ([1, 32, 28, 28], [64, 32, 3, 3], 2, None, widened),
        ([1, 64, 10, 10], [64, 64, 3, 3], 1, None, widened),
        ([1, 256, 6, 2], [128, 256, 3, 3], 1, after, widened),
        ([1, 128, 9, 13], [96, 128, 3, 3], 2, None, im2col),
        ([1, 16, 5, 10], [8, 16, 3, 3], 1, None, tiled),
    ] {
        let path = match path {
            "im2col" if !ctx.has_subgroups_of_8() => widened,
            p => p,
        };
        let op = Conv2d {
            stride: [stride, stride],
            pads: [1, 1, 1, 1],
            bias: true,
            epilogue: Epilogue {
                activation: relu,
                residual,
            },
            ..Default::default()
        };
        let c = Case { x, w, op };
        check(&ctx, &mut rng, &c, &[None]);
        let labels = dispatch_labels(&ctx, &mut rng, &c);
        match path {
            "widened" => assert!(
                labels.iter().all(|l| !l.contains("Tiled"))
                    && labels.iter().any(|l| l.contains("K3")),
                "x{x:?} w{w:?}: {labels:?}"
            ),
            "im2col" => assert!(labels[0].starts_with("Conv Im2col"), "{labels:?}"),
            _ => assert_eq!(labels, ["Conv Tiled 3x3"], "x{x:?} w{w:?}"),
        }
        // Where both run (32 output pixels or more), the autotune's candidates are the product
        // and the widened input (forced: the widened path, against the twin), not the plain
        // tiled kernel.
        let both = path != tiled && ctx.has_subgroups_of_8();
        if let Some((_, ops)) = c.op.variants(&ctx, &[&x, &w]).filter(|_| both) {
            tuned += 1;
            let names: Vec<&str> = ops.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["Im2col", "Widened"], "x{x:?} w{w:?}");
            let forced = Case {
                x,
                w,
                op: Conv2d {
                    kernel: Some(ConvKernel::Widened),
                    ..c.op.clone()
                },
            };
            check(&ctx, &mut rng, &forced, &[Some(ConvKernel::Widened)]);
            let labels = dispatch_labels(&ctx, &mut rng, &forced);
            assert!(
                labels.iter().any(|l| l.contains("K3")) && !labels[0].contains("Im2col"),
                "x{x:?} w{w:?}: {labels:?}"
            );
        }
    }
    assert!(
        tuned >= 4 || !ctx.has_subgroups_of_8(),
        "{tuned} cases with candidates"
    );
}

#[test]
fn bad_calls_are_errors_naming_op_and_tensor() {
    let op = Conv2d::default();
    let e = op
        .output_shapes(&[&[1, 3, 8, 8], &[4, 2, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Conv") && e.contains("`w`") && e.contains("[4, 2, 3, 3]"),
        "{e}"
    );
    let e = op
        .output_shapes(&[&[1, 0, 8, 8], &[4, 0, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("zero-sized") && e.contains("`x`"), "{e}");
    let e = op
        .output_shapes(&[&[1, 3, 2, 8], &[4, 3, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("larger") || e.contains("padded"), "{e}");
    let e = op
        .output_shapes(&[&[1, 3, 8], &[4, 3, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("4-D") && e.contains("`x`"), "{e}");
    let biased = Conv2d {
        bias: true,
        ..Default::default()
    };
    let e = biased
        .output_shapes(&[&[1, 3, 8, 8], &[4, 3, 3, 3], &[3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("bias") && e.contains("[4]"), "{e}");
    let e = Conv2d {
        groups: 2,
        ..Default::default()
    }
    .output_shapes(&[&[1, 3, 8, 8], &[4, 1, 3, 3]])
    .unwrap_err()
    .to_string();
    assert!(e.contains("groups"), "{e}");
    let r = Conv2d {
        epilogue: Epilogue {
            activation: None,
            residual: Some(Residual::BeforeActivation),
        },
        ..Default::default()
    };
    let e = r
        .output_shapes(&[&[1, 3, 8, 8], &[4, 3, 3, 3], &[1, 4, 8, 8]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("residual") && e.contains("[1, 4, 6, 6]"), "{e}");
    // An unsupported fused activation is an error at prepare time, not a panic.
    let ctx = ctx();
    let x = ctx.upload(&Tensor::zeros(&[1, 1, 4, 4])).unwrap();
    let w = ctx.upload(&Tensor::zeros(&[1, 1, 3, 3])).unwrap();
    let sig = Conv2d {
        epilogue: Epilogue::act(Unary::Erf),
        ..Default::default()
    };
    assert!(run(&ctx, &sig, &[&x, &w]).is_err());
}

#[test]
fn two_by_two_phase_convs_match_cpu_twin() {
    // conv2d_k2sg (the conv over a ConvTranspose's input to its 4 stride phases: 2x2, stride
    // 1, pads right / bottom 1): a 64-wide map, a ragged 20-wide one with 5 blocks (a group of
    // 4 and one) over 2 images and odd rows, Cin in chunks (300 x 4 taps x 4 blocks exceed the
    // uniform block) with a residual and ReLU; against the twin, with row8 beside it.
    let ctx = ctx();
    let mut rng = Rng::new(40);
    let relu_res = Epilogue {
        activation: Some(Unary::Relu),
        residual: Some(Residual::BeforeActivation),
    };
    for (x, w, epilogue) in [
        ([1, 32, 8, 64], [64, 32, 2, 2], Epilogue::none()),
        ([2, 12, 5, 20], [20, 12, 2, 2], Epilogue::act(Unary::Relu)),
        ([1, 300, 4, 8], [8, 300, 2, 2], relu_res),
    ] {
        let op = Conv2d {
            pads: [0, 0, 1, 1],
            bias: true,
            epilogue,
            ..Default::default()
        };
        if ctx.has_subgroups_of_8() {
            assert_eq!(op.kernel_on(&ctx, &x, &w), ConvKernel::K2sg, "{x:?} {w:?}");
        }
        check(
            &ctx,
            &mut rng,
            &Case { x, w, op },
            &[None, Some(ConvKernel::Row8)],
        );
    }
}

#[test]
fn im2col_products_match_cpu_twin() {
    // ConvKernel::Im2col in its rows layout (patches, one MatMul, rows to NCHW with the
    // epilogue: three dispatches) and its W P layout (one image, OH OW % 4 == 0, Cout >= 32:
    // the transposed patches and one MatMul with a bias column and the epilogue, or the
    // MatMul alone on x for a pointwise conv). Rows: a ResNet stem of 16 channels (7x7 stride
    // 2, 147 taps padded to 148) and a deep 3x3 layer (256 -> 256 on a 7x7 map, 36 weight
    // blocks) where the automatic choice takes it; forced on strides, dilations, uneven pads
    // and kernels, batches, no bias, a 1x1 stride-2 downsample, a residual before or after the
    // activation. W P: a 64-channel stem, pointwise convs (automatic where OH OW % 16 == 0),
    // Cin % 4 != 0 (patches), a residual after the activation. Convs on 1x1 maps (rows,
    // matmul_gemv; automatic where the weights are deep). Every case twice, bit-identical.
    let ctx = ctx();
    if !ctx.has_subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(41);
    let relu = Some(Unary::Relu);
    let sigmoid = Some(Unary::Sigmoid);
    let before = Some(Residual::BeforeActivation);
    let after = Some(Residual::AfterActivation);
    let conv = |stride: usize, dil: usize, pads: [usize; 4], bias, activation, residual| Conv2d {
        stride: [stride, stride],
        dilation: [dil, dil],
        pads,
        bias,
        epilogue: Epilogue {
            activation,
            residual,
        },
        ..Default::default()
    };
    // (x, w, op, the automatic choice takes it, dispatches)
    let cases = [
        (
            [1, 3, 64, 64],
            [16, 3, 7, 7],
            conv(2, 1, [3; 4], true, relu, None),
            true,
            3,
        ),
        (
            [1, 256, 7, 7],
            [256, 256, 3, 3],
            conv(1, 1, [1; 4], true, relu, before),
            true,
            3,
        ),
        (
            [2, 5, 9, 11],
            [12, 5, 3, 2],
            conv(2, 2, [1, 0, 2, 1], true, None, None),
            false,
            3,
        ),
        (
            [2, 8, 10, 10],
            [8, 8, 3, 3],
            conv(1, 1, [1; 4], false, relu, after),
            false,
            3,
        ),
        (
            [1, 64, 14, 14],
            [128, 64, 1, 1],
            conv(2, 1, [0; 4], true, None, None),
            false,
            3,
        ),
        (
            [3, 6, 12, 8],
            [20, 6, 5, 5],
            conv(1, 1, [2; 4], true, sigmoid, before),
            false,
            3,
        ),
        (
            [1, 3, 64, 64],
            [64, 3, 7, 7],
            conv(2, 1, [3; 4], true, relu, None),
            true,
            2,
        ),
        (
            [1, 32, 16, 16],
            [48, 32, 1, 1],
            conv(1, 1, [0; 4], true, relu, before),
            true,
            1,
        ),
        (
            [1, 40, 4, 6],
            [36, 40, 1, 1],
            conv(1, 1, [0; 4], false, None, None),
            false,
            1,
        ),
        (
            [1, 6, 8, 8],
            [32, 6, 1, 1],
            conv(1, 1, [0; 4], true, None, None),
            false,
            2,
        ),
        (
            [1, 16, 8, 8],
            [32, 16, 3, 3],
            conv(1, 1, [1; 4], true, relu, after),
            false,
            2,
        ),
        (
            [1, 24, 14, 14],
            [40, 24, 1, 1],
            conv(1, 1, [0; 4], true, relu, None),
            false,
            1,
        ),
        // 1x1 maps (a classifier head, a squeeze-excite block of 2 images): rows on matmul_gemv.
        (
            [1, 256, 1, 1],
            [512, 256, 1, 1],
            conv(1, 1, [0; 4], true, relu, None),
            true,
            3,
        ),
        (
            [2, 64, 1, 1],
            [16, 64, 1, 1],
            conv(1, 1, [0; 4], true, relu, None),
            false,
            3,
        ),
    ];
    for (x, w, op, auto, n) in cases {
        if auto {
            assert_eq!(
                op.kernel_on(&ctx, &x, &w),
                ConvKernel::Im2col,
                "x{x:?} w{w:?}"
            );
        }
        let forced = Conv2d {
            kernel: Some(ConvKernel::Im2col),
            ..op.clone()
        };
        let c = Case { x, w, op: forced };
        check(&ctx, &mut rng, &c, &[Some(ConvKernel::Im2col)]);
        // Bit-identical across runs (no reduction order left to chance).
        let mut ins = vec![rng.tensor(&x), rng.tensor(&w)];
        if c.op.bias {
            ins.push(rng.tensor(&[w[0]]));
        }
        if c.op.epilogue.residual.is_some() {
            let probe = Conv2d {
                bias: false,
                epilogue: Epilogue::none(),
                ..c.op.clone()
            };
            ins.push(rng.tensor(&probe.output_shapes(&[&x, &w]).unwrap()[0]));
        }
        let gpu: Vec<_> = ins.iter().map(|t| ctx.upload(t).unwrap()).collect();
        let refs: Vec<_> = gpu.iter().collect();
        let once = |_| {
            ctx.download(&run(&ctx, &c.op, &refs).unwrap()[0])
                .unwrap()
                .data
        };
        let runs: Vec<Vec<f32>> = (0..2).map(once).collect();
        assert_eq!(runs[0], runs[1], "x{x:?} w{w:?}: runs differ");
        let labels = dispatch_labels(&ctx, &mut rng, &c);
        assert_eq!(labels.len(), n, "x{x:?} w{w:?}: {labels:?}");
        let first = if n == 1 { "MatMul sg" } else { "Conv Im2col" };
        assert!(labels[0].starts_with(first), "{labels:?}");
        if x[2] * x[3] == 1 {
            assert!(labels[1].contains("MatMul gemv"), "{labels:?}");
        }
    }
    // Where the direct kernels serve well (a 28x28 map: 784 pixels per weight block), the
    // automatic choice keeps them.
    let op = Conv2d {
        pads: [1; 4],
        bias: true,
        ..Default::default()
    };
    assert_eq!(
        op.kernel_on(&ctx, &[1, 128, 28, 28], &[128, 128, 3, 3]),
        ConvKernel::K3sg
    );
}
