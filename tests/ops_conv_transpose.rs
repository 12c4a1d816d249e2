//! conv_transpose2d: the gather kernel and the stride-2 fast paths (k2s2, s2) against the CPU
//! twin (which scatters: an independent formulation).
mod common;
use bevrt::internals::ops::conv::{Epilogue, Residual};
use bevrt::internals::ops::conv_transpose::{ConvTranspose2d, ConvTransposeKernel};
use bevrt::internals::ops::elementwise::Unary;
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

fn check(
    ctx: &bevrt::internals::gpu::Context,
    rng: &mut Rng,
    x: [usize; 4],
    w: [usize; 4],
    op: &ConvTranspose2d,
    expect: ConvTransposeKernel,
) -> Vec<usize> {
    let mut inputs = vec![rng.tensor(&x), rng.tensor(&w)];
    let (out, pads) = op.resolve(&x, &w).unwrap();
    if op.bias {
        inputs.push(rng.tensor(&[out[1]]));
    }
    if op.epilogue.residual.is_some() {
        inputs.push(rng.tensor(&out));
    }
    // The phase-conv path takes over the doubling k3 / k2 cases (the rule restated here).
    let phases = op.stride == [2, 2]
        && op.groups == 1
        && op.dilation == [1, 1]
        && op.epilogue.residual.is_none()
        && out[2] == 2 * x[2]
        && out[3] == 2 * x[3]
        && x[3] % 4 == 0
        && ((w[2..] == [3, 3] && pads == [1; 4]) || (w[2..] == [2, 2] && pads == [0; 4]));
    let auto = op.kernel_for(&w, out, pads, &x);
    if phases {
        assert_eq!(auto, ConvTransposeKernel::Phases, "{op:?} x{x:?} w{w:?}");
    } else {
        assert_eq!(auto, expect, "{op:?} x{x:?} w{w:?}");
    }
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let want = op.cpu(&refs).unwrap().remove(0);
    let gpu: Vec<_> = inputs.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let grefs: Vec<_> = gpu.iter().collect();
    let mut kernels = vec![ConvTransposeKernel::Direct];
    if expect != ConvTransposeKernel::Direct {
        kernels.push(expect);
    }
    if phases {
        kernels.push(ConvTransposeKernel::Phases);
    }
    for k in kernels {
        let forced = ConvTranspose2d {
            kernel: Some(k),
            ..op.clone()
        };
        let got = ctx
            .download(&run(ctx, &forced, &grefs).unwrap()[0])
            .unwrap();
        assert_eq!(got.shape, want.shape);
        assert_close(
            &format!("{k:?} x{x:?} w{w:?} {op:?}"),
            &got.data,
            &want.data,
            1e-4,
        );
    }
    want.shape
}

fn ct(stride: usize, pads: [usize; 4], bias: bool) -> ConvTranspose2d {
    ConvTranspose2d {
        stride: [stride, stride],
        pads,
        bias,
        ..Default::default()
    }
}

#[test]
fn general_transposed_convs_match_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(20);
    use ConvTransposeKernel::{Direct, S2};
    assert_eq!(
        check(
            &ctx,
            &mut rng,
            [1, 3, 5, 7],
            [3, 4, 3, 3],
            &ct(1, [0; 4], true),
            Direct
        ),
        [1, 4, 7, 9]
    );
    assert_eq!(
        check(
            &ctx,
            &mut rng,
            [1, 3, 5, 7],
            [3, 2, 3, 3],
            &ct(2, [1, 1, 1, 1], true),
            S2
        ),
        [1, 2, 9, 13]
    );
    check(
        &ctx,
        &mut rng,
        [2, 2, 1, 1],
        [2, 3, 3, 3],
        &ct(2, [0; 4], false),
        S2,
    );
    check(
        &ctx,
        &mut rng,
        [1, 4, 6, 5],
        [4, 3, 4, 4],
        &ct(2, [1, 0, 2, 1], true),
        S2,
    );
    let dil = ConvTranspose2d {
        stride: [2, 3],
        dilation: [2, 1],
        output_padding: [1, 2],
        bias: true,
        ..Default::default()
    };
    check(&ctx, &mut rng, [1, 2, 4, 5], [2, 3, 3, 2], &dil, Direct);
    let grouped = ConvTranspose2d {
        stride: [2, 2],
        groups: 2,
        pads: [1, 1, 1, 1],
        output_padding: [1, 1],
        bias: true,
        ..Default::default()
    };
    check(&ctx, &mut rng, [1, 4, 5, 6], [4, 3, 3, 3], &grouped, Direct);
    let depthwise = ConvTranspose2d {
        stride: [2, 2],
        groups: 4,
        bias: true,
        ..Default::default()
    };
    check(
        &ctx,
        &mut rng,
        [1, 4, 3, 5],
        [4, 1, 2, 2],
        &depthwise,
        Direct,
    );
}

#[test]
fn k2s2_fast_path_matches_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(21);
    use ConvTransposeKernel::K2S2;
    assert_eq!(
        check(
            &ctx,
            &mut rng,
            [1, 8, 4, 6],
            [8, 4, 2, 2],
            &ct(2, [0; 4], true),
            K2S2
        ),
        [1, 4, 8, 12]
    );
    check(
        &ctx,
        &mut rng,
        [2, 3, 7, 13],
        [3, 5, 2, 2],
        &ct(2, [0; 4], false),
        K2S2,
    );
    check(
        &ctx,
        &mut rng,
        [1, 5, 1, 1],
        [5, 7, 2, 2],
        &ct(2, [0; 4], true),
        K2S2,
    );
    // Pads crop the output; the fast path still covers every output pixel.
    check(
        &ctx,
        &mut rng,
        [1, 4, 5, 5],
        [4, 6, 2, 2],
        &ct(2, [1, 0, 0, 1], true),
        K2S2,
    );
    // Output padding beyond the end pad leaves pixels with no input: the general s2 kernel takes it.
    let op = ConvTranspose2d {
        stride: [2, 2],
        output_padding: [1, 1],
        bias: true,
        ..Default::default()
    };
    check(
        &ctx,
        &mut rng,
        [1, 4, 3, 4],
        [4, 4, 2, 2],
        &op,
        ConvTransposeKernel::S2,
    );
    // A medium decoder shape with the fused epilogue, twice: bit-identical.
    for residual in [
        None,
        Some(Residual::BeforeActivation),
        Some(Residual::AfterActivation),
    ] {
        let op = ConvTranspose2d {
            epilogue: Epilogue {
                activation: Some(Unary::Relu),
                residual,
            },
            ..ct(2, [0; 4], true)
        };
        check(&ctx, &mut rng, [1, 32, 16, 24], [32, 16, 2, 2], &op, K2S2);
    }
    let op = ConvTranspose2d {
        epilogue: Epilogue::act(Unary::LeakyRelu { alpha: 0.1 }),
        ..ct(2, [0; 4], true)
    };
    let (x, w, b) = (
        rng.tensor(&[1, 16, 8, 8]),
        rng.tensor(&[16, 8, 2, 2]),
        rng.tensor(&[8]),
    );
    let g = [
        ctx.upload(&x).unwrap(),
        ctx.upload(&w).unwrap(),
        ctx.upload(&b).unwrap(),
    ];
    let a = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1], &g[2]]).unwrap()[0])
        .unwrap();
    let again = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1], &g[2]]).unwrap()[0])
        .unwrap();
    assert_eq!(a.data, again.data, "bit-identical runs");
    assert_close(
        "leaky k2s2",
        &a.data,
        &op.cpu(&[&x, &w, &b]).unwrap()[0].data,
        1e-4,
    );
}

#[test]
fn s2_fast_path_matches_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(23);
    use ConvTransposeKernel::S2;
    let s2 = |pads: usize, out_pad: usize, bias: bool| ConvTranspose2d {
        stride: [2, 2],
        pads: [pads; 4],
        output_padding: [out_pad; 2],
        bias,
        ..Default::default()
    };
    // The BEV decoder's three upsamplings (3x3, pads 1, output_padding 1) at reduced channels.
    for (x, w, out) in [
        ([1, 24, 8, 16], [24, 12, 3, 3], [1, 12, 16, 32]),
        ([1, 12, 16, 32], [12, 8, 3, 3], [1, 8, 32, 64]),
        ([1, 8, 32, 64], [8, 4, 3, 3], [1, 4, 64, 128]),
    ] {
        assert_eq!(check(&ctx, &mut rng, x, w, &s2(1, 1, true), S2), out);
    }
    // Odd sizes, Cout not a multiple of 4, batch 2, every pads / output_padding / bias mix.
    for pads in [0, 1] {
        for out_pad in [0, 1] {
            for bias in [false, true] {
                check(
                    &ctx,
                    &mut rng,
                    [2, 5, 7, 9],
                    [5, 7, 3, 3],
                    &s2(pads, out_pad, bias),
                    S2,
                );
            }
        }
    }
    // Asymmetric pads, odd output, a 1x1 input, other kernel sizes.
    check(
        &ctx,
        &mut rng,
        [1, 3, 5, 6],
        [3, 5, 3, 3],
        &ct(2, [0, 1, 1, 0], true),
        S2,
    );
    check(
        &ctx,
        &mut rng,
        [1, 6, 1, 1],
        [6, 3, 3, 3],
        &s2(1, 1, true),
        S2,
    );
    check(
        &ctx,
        &mut rng,
        [1, 4, 6, 5],
        [4, 6, 5, 4],
        &ct(2, [2, 1, 2, 2], true),
        S2,
    );
    check(
        &ctx,
        &mut rng,
        [1, 4, 6, 5],
        [4, 6, 1, 3],
        &ct(2, [0, 1, 0, 0], false),
        S2,
    );
    // Pads larger than the kernel reach: taps above / left of the input are skipped.
    check(
        &ctx,
        &mut rng,
        [1, 3, 6, 7],
        [3, 4, 3, 3],
        &ct(2, [3, 3, 2, 2], true),
        S2,
    );
    // With the fused epilogue (each residual placement, leaky ReLU), and bit-identical reruns.
    for residual in [
        None,
        Some(Residual::BeforeActivation),
        Some(Residual::AfterActivation),
    ] {
        let op = ConvTranspose2d {
            epilogue: Epilogue {
                activation: Some(Unary::Relu),
                residual,
            },
            ..s2(1, 1, true)
        };
        check(&ctx, &mut rng, [1, 16, 9, 11], [16, 10, 3, 3], &op, S2);
    }
    let op = ConvTranspose2d {
        epilogue: Epilogue::act(Unary::LeakyRelu { alpha: 0.1 }),
        ..s2(1, 1, true)
    };
    let (x, w, b) = (
        rng.tensor(&[1, 8, 6, 10]),
        rng.tensor(&[8, 8, 3, 3]),
        rng.tensor(&[8]),
    );
    let g = [
        ctx.upload(&x).unwrap(),
        ctx.upload(&w).unwrap(),
        ctx.upload(&b).unwrap(),
    ];
    let a = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1], &g[2]]).unwrap()[0])
        .unwrap();
    let again = ctx
        .download(&run(&ctx, &op, &[&g[0], &g[1], &g[2]]).unwrap()[0])
        .unwrap();
    assert_eq!(a.data, again.data, "bit-identical runs");
    assert_close(
        "leaky s2",
        &a.data,
        &op.cpu(&[&x, &w, &b]).unwrap()[0].data,
        1e-4,
    );
    // Other strides, dilation and groups keep the gather kernel even when s2 is forced.
    for op in [
        ConvTranspose2d {
            stride: [2, 1],
            kernel: Some(S2),
            ..Default::default()
        },
        ConvTranspose2d {
            stride: [2, 2],
            dilation: [2, 2],
            kernel: Some(S2),
            ..Default::default()
        },
    ] {
        check(
            &ctx,
            &mut rng,
            [1, 2, 4, 5],
            [2, 3, 3, 3],
            &op,
            ConvTransposeKernel::Direct,
        );
    }
}

#[test]
fn output_shape_attribute_sets_the_pads() {
    let mut rng = Rng::new(22);
    let ctx = ctx();
    // Full extent 2 * (5 - 1) + 3 = 11; asking for 10 trims one pixel: at the begin by default,
    // at the end with SAME_UPPER.
    let lower = ConvTranspose2d {
        stride: [2, 2],
        output_shape: Some([10, 11]),
        bias: true,
        ..Default::default()
    };
    assert_eq!(
        lower.resolve(&[1, 2, 5, 5], &[2, 3, 3, 3]).unwrap(),
        ([1, 3, 10, 11], [1, 0, 0, 0])
    );
    let upper = ConvTranspose2d {
        same_upper: true,
        ..lower.clone()
    };
    assert_eq!(
        upper.resolve(&[1, 2, 5, 5], &[2, 3, 3, 3]).unwrap(),
        ([1, 3, 10, 11], [0, 0, 1, 0])
    );
    for op in [lower, upper] {
        check(
            &ctx,
            &mut rng,
            [1, 2, 5, 5],
            [2, 3, 3, 3],
            &op,
            ConvTransposeKernel::S2,
        );
    }
}

#[test]
fn bad_calls_are_errors_naming_op_and_tensor() {
    let op = ConvTranspose2d::default();
    let e = op
        .output_shapes(&[&[1, 3, 4, 4], &[2, 3, 2, 2]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("ConvTranspose") && e.contains("`w`") && e.contains("[2, 3, 2, 2]"),
        "{e}"
    );
    let e = op
        .output_shapes(&[&[1, 3, 0, 4], &[3, 3, 2, 2]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("zero-sized"), "{e}");
    let e = ct(1, [2, 2, 2, 2], false)
        .output_shapes(&[&[1, 3, 1, 1], &[3, 3, 2, 2]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("pads"), "{e}");
    let e = ConvTranspose2d {
        output_shape: Some([40, 40]),
        ..Default::default()
    }
    .output_shapes(&[&[1, 3, 4, 4], &[3, 3, 2, 2]])
    .unwrap_err()
    .to_string();
    assert!(e.contains("output_shape"), "{e}");
    let e = ConvTranspose2d {
        bias: true,
        ..Default::default()
    }
    .output_shapes(&[&[1, 3, 4, 4], &[3, 3, 2, 2], &[2]])
    .unwrap_err()
    .to_string();
    assert!(e.contains("bias") && e.contains("[3]"), "{e}");
}

#[test]
fn phase_conv_path_matches_cpu_twin() {
    // ConvTransposeKernel::Phases: batches, odd heights, cout not a multiple of 4, with and
    // without bias, ReLU in the epilogue, for both the k3 / pad 1 / output_padding 1 and the
    // k2 / pad 0 doubling.
    let ctx = ctx();
    let mut rng = Rng::new(27);
    for (x, w, pads, out_pad, bias) in [
        ([2, 5, 3, 8], [5, 3, 3, 3], 1, 1, true),
        ([1, 7, 1, 4], [7, 6, 3, 3], 1, 1, false),
        ([3, 4, 5, 12], [4, 5, 2, 2], 0, 0, true),
    ] {
        let op = ConvTranspose2d {
            stride: [2, 2],
            pads: [pads; 4],
            output_padding: [out_pad; 2],
            bias,
            epilogue: Epilogue::act(Unary::Relu),
            ..Default::default()
        };
        let expect = if w[2] == 3 {
            ConvTransposeKernel::S2
        } else {
            ConvTransposeKernel::K2S2
        };
        let out = check(&ctx, &mut rng, x, w, &op, expect);
        assert_eq!(out, vec![x[0], w[1], 2 * x[2], 2 * x[3]]);
    }
}
