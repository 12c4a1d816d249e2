//! Work over the storage-binding limit (`ops::divide`): elementwise, conv and matmul ops whose
//! tensors are larger than one binding run in pieces and give the CPU twin's values; a model
//! runs whole under a lowered limit with the outputs of the full-size run; an op that cannot
//! divide its work is an error naming it. Most cases lower the context's limit (a context of
//! its own, so small tensors exercise the division); one Add is over lavapipe's real 128 MiB.
mod common;
mod onnx_common;

use std::collections::HashMap;
use std::sync::Arc;

use bevrt::internals::gpu::Context;
use bevrt::internals::ops::conv::{Conv2d, ConvKernel, Epilogue, Residual};
use bevrt::internals::ops::elementwise::{Binary, Unary};
use bevrt::internals::ops::fused_elementwise::{FusedElementwise, Operand, Step};
use bevrt::internals::ops::group_norm::GroupNorm;
use bevrt::internals::ops::layout::StridedCopy;
use bevrt::internals::ops::matmul::{Gemm, MatMul};
use bevrt::internals::ops::norm::{BatchNorm, LayerNorm};
use bevrt::internals::ops::pool::{Pool, PoolKind};
use bevrt::internals::ops::reduce::Reduce;
use bevrt::internals::ops::resize::{CoordMode, NearestMode, Resize, ResizeMode};
use bevrt::internals::ops::softmax::Softmax;
use bevrt::internals::ops::{run, Op};
use bevrt::onnx::proto::*;
use bevrt::session::{Session, SessionOptions};
use bevrt::tensor::Tensor;
use common::*;
use onnx_common::{f32_tensor, int_attr, ints_attr, model, node, vi};

/// A context of its own whose storage bindings are held to `limit` bytes, with offsets on
/// `align` bytes (at least the adapter's own alignment, so the views stay valid).
fn limited(limit: u32, align: u32) -> Context {
    let mut ctx = Context::new().expect("GPU adapter");
    ctx.limits.max_storage_buffer_binding_size = u64::from(limit);
    ctx.limits.min_storage_buffer_offset_alignment =
        align.max(ctx.limits.min_storage_buffer_offset_alignment);
    ctx
}

/// Runs `op` on `inputs` under `ctx` and compares with its CPU twin within `tol`.
fn check(ctx: &Context, case: &str, op: &dyn Op, inputs: &[Tensor], tol: f32) {
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let want = op.cpu(&refs).unwrap().remove(0);
    let limit = ctx.limits.max_storage_buffer_binding_size as usize;
    assert!(
        inputs
            .iter()
            .map(|t| t.numel())
            .chain([want.numel()])
            .max()
            .unwrap()
            * 4
            > limit,
        "{case}: no tensor over the limit, nothing divides"
    );
    let gpu: Vec<_> = inputs.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let grefs: Vec<_> = gpu.iter().collect();
    let got = run(ctx, op, &grefs).unwrap_or_else(|e| panic!("{case}: {e}"));
    let got = ctx.download(&got[0]).unwrap();
    assert_eq!(got.shape, want.shape, "{case}: shape");
    assert_close(case, &got.data, &want.data, tol);
}

#[test]
fn elementwise_ops_and_reductions_divide() {
    let ctx = limited(4096, 64);
    let mut rng = Rng::new(11);
    let x = rng.tensor(&[2, 6, 20, 24]);
    for other in [
        vec![2, 6, 20, 24],
        vec![1, 6, 1, 1],
        vec![24],
        vec![2, 1, 20, 1],
        vec![1],
    ] {
        let y = rng.tensor(&other);
        for op in [Binary::Add, Binary::Mul, Binary::Sub] {
            let case = format!("{op:?} {other:?}");
            check(&ctx, &case, &op, &[x.clone(), y.clone()], 0.0);
        }
        // The smaller operand first: the output is still the big shape.
        check(&ctx, "Sub swapped", &Binary::Sub, &[y, x.clone()], 0.0);
    }
    check(&ctx, "Relu", &Unary::Relu, std::slice::from_ref(&x), 0.0);
    // An odd element count: pieces are not whole vec4s.
    check(
        &ctx,
        "Tanh odd",
        &Unary::Tanh,
        &[rng.tensor(&[3, 7, 61])],
        1e-6,
    );
    // x * sigmoid(x) + b, one generated kernel.
    let silu = FusedElementwise {
        inputs: 2,
        steps: vec![
            Step::Unary(Unary::Sigmoid, Operand::Input(0)),
            Step::Binary(Binary::Mul, Operand::Input(0), Operand::Step(0)),
            Step::Binary(Binary::Add, Operand::Step(1), Operand::Input(1)),
        ],
    };
    let b = rng.tensor(&[1, 6, 1, 1]);
    check(&ctx, "fused SiLU + b", &silu, &[x.clone(), b], 1e-6);
    // Reductions divide over their kept axes; their small outputs are gathered.
    for (axes, keepdims) in [
        (vec![2, 3], true),
        (vec![2, 3], false),
        (vec![3], true),
        (vec![3], false),
    ] {
        let case = format!("ReduceMean {axes:?} keepdims {keepdims}");
        check(
            &ctx,
            &case,
            &Reduce::mean(axes, keepdims),
            std::slice::from_ref(&x),
            1e-6,
        );
    }
}

/// A biased conv: `k` = (pad, stride, groups), the epilogue, and a forced kernel (None: the
/// op's choice).
fn conv(k: [usize; 3], epilogue: Epilogue, kernel: Option<ConvKernel>) -> Conv2d {
    Conv2d {
        pads: [k[0]; 4],
        stride: [k[1]; 2],
        groups: k[2],
        bias: true,
        epilogue,
        kernel,
        ..Default::default()
    }
}

#[test]
fn convs_divide_over_output_channels_and_groups() {
    let ctx = limited(16 * 1024, 32);
    let mut rng = Rng::new(12);
    let ep = |residual| Epilogue {
        activation: Some(Unary::Relu),
        residual,
    };
    let (relu, none) = (ep(None), Epilogue::none());
    let (add_relu, add_after) = (
        ep(Some(Residual::BeforeActivation)),
        ep(Some(Residual::AfterActivation)),
    );
    let direct = Some(ConvKernel::Direct);
    // (case, x, w, (pad, stride, groups), epilogue, kernel); from "input over" on, the input
    // is over the limit and its channels are summed in pieces.
    type Case = (
        &'static str,
        [usize; 4],
        [usize; 4],
        [usize; 3],
        Epilogue,
        Option<ConvKernel>,
    );
    #[rustfmt::skip]
    let cases: [Case; 11] = [
        ("3x3 dense", [1, 5, 30, 34], [12, 5, 3, 3], [1, 1, 1], relu, None),
        ("1x1", [1, 16, 20, 24], [24, 16, 1, 1], [0, 1, 1], none, None),
        ("3x3 stride 2", [1, 6, 40, 44], [10, 6, 3, 3], [1, 2, 1], relu, None),
        ("groups 4", [1, 8, 24, 30], [16, 2, 3, 3], [1, 1, 4], relu, None),
        ("depthwise + add", [1, 12, 24, 28], [12, 1, 3, 3], [1, 1, 12], add_relu, None),
        ("batch 2", [2, 4, 24, 24], [8, 4, 3, 3], [1, 1, 1], relu, None),
        ("input over, 1x1", [1, 16, 24, 32], [16, 16, 1, 1], [0, 1, 1], none, None),
        ("input over, 1x1 + act", [1, 12, 24, 32], [6, 12, 1, 1], [0, 1, 1], relu, None),
        ("input over, add after", [1, 7, 26, 30], [6, 7, 3, 3], [1, 1, 1], add_after, None),
        ("input over, batch 3", [3, 6, 22, 32], [9, 6, 3, 3], [1, 1, 1], add_relu, None),
        ("input over, fed weights", [1, 9, 20, 26], [4, 9, 3, 3], [1, 1, 1], relu, direct),
    ];
    for (case, xs, ws, k, epilogue, kernel) in cases {
        let op = conv(k, epilogue, kernel);
        let mut inputs = vec![rng.tensor(&xs), rng.tensor(&ws), rng.tensor(&[ws[0]])];
        if op.epilogue.residual.is_some() {
            let probe = Conv2d {
                bias: false,
                epilogue: Epilogue::none(),
                ..op.clone()
            };
            let s = probe.output_shapes(&[&xs, &ws]).unwrap().remove(0);
            inputs.push(rng.tensor(&s));
        }
        check(&ctx, case, &op, &inputs, 2e-5);
    }
}

#[test]
fn row_ops_norms_pools_and_resizes_divide() {
    let ctx = limited(8 * 1024, 32);
    let mut rng = Rng::new(18);
    let x = rng.tensor(&[2, 8, 16, 24]);
    let c = |rng: &mut Rng| rng.tensor(&[8]);
    // Rows: the axes before the normalised one divide.
    check(
        &ctx,
        "Softmax last axis",
        &Softmax::new(-1),
        std::slice::from_ref(&x),
        1e-6,
    );
    check(
        &ctx,
        "Softmax axis 2",
        &Softmax::new(2),
        std::slice::from_ref(&x),
        1e-6,
    );
    let ln = LayerNorm {
        axis: -2,
        epsilon: 1e-5,
    };
    let (scale, bias) = (rng.tensor(&[16, 24]), rng.tensor(&[16, 24]));
    check(&ctx, "LayerNorm", &ln, &[x.clone(), scale, bias], 1e-5);
    // Channels: per-channel parameters follow them; groups divide whole.
    let mut var = c(&mut rng);
    var.data.iter_mut().for_each(|v| *v = v.abs() + 0.1);
    let bn_inputs = [x.clone(), c(&mut rng), c(&mut rng), c(&mut rng), var];
    check(
        &ctx,
        "BatchNorm",
        &BatchNorm { epsilon: 1e-5 },
        &bn_inputs,
        1e-5,
    );
    let inorm = GroupNorm::instance(1e-5);
    check(
        &ctx,
        "InstanceNorm",
        &inorm,
        &[x.clone(), c(&mut rng), c(&mut rng)],
        1e-5,
    );
    for (groups, per_group) in [(4, false), (2, true)] {
        let gn = GroupNorm {
            groups: Some(groups),
            epsilon: 1e-5,
            per_group,
        };
        let p = if per_group { groups } else { 8 };
        let inputs = [x.clone(), rng.tensor(&[p]), rng.tensor(&[p])];
        check(
            &ctx,
            &format!("GroupNorm {groups} per group {per_group}"),
            &gn,
            &inputs,
            1e-5,
        );
    }
    let pool = |kind| Pool {
        kind,
        kernel: vec![3, 3],
        strides: vec![2, 2],
        pads: vec![1, 1, 1, 1],
        dilations: vec![1, 1],
        out_spatial: vec![8, 12],
    };
    check(
        &ctx,
        "MaxPool",
        &pool(PoolKind::Max),
        std::slice::from_ref(&x),
        0.0,
    );
    let avg = pool(PoolKind::Average {
        count_include_pad: false,
    });
    check(&ctx, "AveragePool", &avg, std::slice::from_ref(&x), 1e-6);
    // Planes: each piece the same resize of fewer of them (the 2x paths and the plane kernel).
    for (mode, coord, k) in [
        (ResizeMode::Nearest, CoordMode::Asymmetric, 2),
        (ResizeMode::Linear, CoordMode::HalfPixel, 2),
        (ResizeMode::Linear, CoordMode::AlignCorners, 3),
    ] {
        let small = rng.tensor(&[2, 8, 8, 12]);
        let op = Resize::to_shape(
            mode,
            (coord, NearestMode::Floor),
            &[2, 8, 8, 12],
            &[2, 8, 8 * k, 12 * k],
        );
        check(
            &ctx,
            &format!("Resize {mode:?} {coord:?} x{k}"),
            &op,
            &[small],
            1e-6,
        );
    }
}

#[test]
fn matmuls_divide_over_rows() {
    let ctx = limited(8 * 1024, 64);
    let mut rng = Rng::new(13);
    let a = rng.tensor(&[3, 40, 32]);
    let b = rng.tensor(&[32, 24]);
    let bias = rng.tensor(&[24]);
    let mm = MatMul {
        bias: true,
        epilogue: Epilogue::act(Unary::Relu),
        ..Default::default()
    };
    check(
        &ctx,
        "batched MatMul + bias",
        &mm,
        &[a.clone(), b.clone(), bias],
        1e-5,
    );
    // B batched too: each piece reads its batch's B.
    let bb = rng.tensor(&[3, 32, 24]);
    check(&ctx, "MatMul batched B", &MatMul::default(), &[a, bb], 1e-5);
    let gemm = Gemm {
        trans_b: true,
        c: true,
        alpha: 0.5,
        ..Default::default()
    };
    let (ga, gb, gc) = (
        rng.tensor(&[90, 32]),
        rng.tensor(&[20, 32]),
        rng.tensor(&[20]),
    );
    check(&ctx, "Gemm transB + C", &gemm, &[ga, gb, gc], 1e-5);
}

#[test]
fn ops_that_cannot_divide_are_named_errors() {
    let ctx = limited(4096, 64);
    let mut rng = Rng::new(14);
    let x = ctx.upload(&rng.tensor(&[4, 2048])).unwrap();
    let transpose = StridedCopy::Transpose { perm: vec![1, 0] };
    let e = run(&ctx, &transpose, &[&x])
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        e.contains("Transpose") && e.contains("cannot split its work") && e.contains("4096"),
        "{e}"
    );
    // Softmax divides its rows, but one row of 2048 values is over the limit by itself.
    let e = run(&ctx, &Softmax::new(-1), &[&x])
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        e.contains("Softmax") && e.contains("no division of its work fits"),
        "{e}"
    );
    // A B operand alone over the limit: no division of the rows helps.
    let a = ctx.upload(&rng.tensor(&[4, 64])).unwrap();
    let b = ctx.upload(&rng.tensor(&[64, 32])).unwrap();
    let e = run(&ctx, &MatMul::default(), &[&a, &b])
        .err()
        .expect("must fail")
        .to_string();
    assert!(e.contains("no division of its work fits"), "{e}");
    // A reduction over a middle axis whose rows alone are over the limit: each output piece
    // would read a box of the input that is not contiguous.
    let x = ctx.upload(&rng.tensor(&[1, 6, 20, 24])).unwrap();
    let e = run(&ctx, &Reduce::mean(vec![1], true), &[&x])
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        e.contains("ReduceMean") && e.contains("no division of its work fits"),
        "{e}"
    );
}

/// conv -> relu -> depthwise conv + residual -> squeeze-excite -> x * sigmoid(x) -> reshape -> MatMul + bias and
/// Gemm: every kind of op that divides, in one model.
fn divisible_model() -> Vec<u8> {
    let mut rng = Rng::new(15);
    let mut init = |name: &str, dims: &[i64]| {
        let n: i64 = dims.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.uniform() * 0.5).collect();
        f32_tensor(name, dims, &v)
    };
    let inits = vec![
        init("w1", &[8, 4, 3, 3]),
        init("b1", &[8]),
        init("w2", &[8, 1, 3, 3]),
        init("b2", &[8]),
        init("s", &[1, 8, 1, 1]),
        init("wm", &[768, 4]),
        init("bm", &[4]),
        init("wg", &[4, 768]),
        init("bg", &[4]),
        TensorProto {
            name: "shape".into(),
            dims: vec![2],
            data_type: data_type::INT64,
            int64_data: vec![8, 768],
            ..Default::default()
        },
    ];
    let pads = || ints_attr("pads", &[1, 1, 1, 1]);
    let nodes = vec![
        node("Conv", "c1", &["x", "w1", "b1"], &["c1"], vec![pads()]),
        node("Relu", "r1", &["c1"], &["r1"], vec![]),
        node(
            "Conv",
            "dw",
            &["r1", "w2", "b2"],
            &["dw"],
            vec![pads(), int_attr("group", 8)],
        ),
        node("Add", "res", &["dw", "r1"], &["res"], vec![]),
        node("GlobalAveragePool", "pool", &["res"], &["pool"], vec![]),
        node("Mul", "gate", &["pool", "s"], &["gate"], vec![]),
        node("Mul", "se", &["res", "gate"], &["se"], vec![]),
        node("Sigmoid", "sig", &["se"], &["sig"], vec![]),
        node("Mul", "silu", &["se", "sig"], &["silu"], vec![]),
        node("Reshape", "flat", &["silu", "shape"], &["flat"], vec![]),
        node("MatMul", "mm", &["flat", "wm"], &["mm"], vec![]),
        node("Add", "mmb", &["mm", "bm"], &["y"], vec![]),
        node(
            "Gemm",
            "gemm",
            &["flat", "wg", "bg"],
            &["z"],
            vec![int_attr("transB", 1)],
        ),
    ];
    model(
        nodes,
        inits,
        vec![vi("x", &[1, 4, 24, 32])],
        vec![vi("y", &[8, 4]), vi("z", &[8, 4])],
        17,
    )
}

#[test]
fn a_model_runs_whole_under_a_lowered_limit() {
    let bytes = divisible_model();
    let x = Rng::new(16).tensor(&[1, 4, 24, 32]);
    let inputs = HashMap::from([("x".to_string(), x)]);
    let mut full = Session::from_bytes(&bytes).expect("load");
    let want = full.run(&inputs).expect("run");
    // 16 KiB: the 24 KiB activations (c1, dw, the flattened A of the products) divide.
    let opts = SessionOptions {
        context: Some(Arc::new(limited(16 * 1024, 256))),
        ..Default::default()
    };
    let mut small = Session::from_bytes_with(&bytes, &opts).expect("load under the limit");
    let got = small.run(&inputs).expect("run under the limit");
    assert!(
        small.plan().unwrap().dispatch_count() > full.plan().unwrap().dispatch_count(),
        "the lowered limit must divide some step"
    );
    for k in ["y", "z"] {
        assert_close(k, &got[k].data, &want[k].data, 1e-5);
    }
}

#[test]
fn an_add_over_the_real_binding_limit_runs() {
    let ctx = ctx();
    let limit = ctx.limits.max_storage_buffer_binding_size as usize;
    // Just over the adapter's limit (lavapipe: 128 MiB -> 36 planes of 1024 x 1024 floats),
    // where the buffer limit allows such a tensor at all.
    let planes = limit / (4 << 20) + 4;
    if ((planes * 4) << 20) as u64 > ctx.limits.max_buffer_size {
        eprintln!("skipped: the adapter's buffers are no larger than its bindings");
        return;
    }
    let mut rng = Rng::new(17);
    let x = rng.tensor(&[1, planes, 1024, 1024]);
    let y = rng.tensor(&[1, planes, 1, 1]);
    let want = Binary::Add.cpu(&[&x, &y]).unwrap().remove(0);
    let (gx, gy) = (ctx.upload(&x).unwrap(), ctx.upload(&y).unwrap());
    drop(x);
    let got = run(&ctx, &Binary::Add, &[&gx, &gy]).unwrap();
    assert_eq!(ctx.download(&got[0]).unwrap().data, want.data);
}
