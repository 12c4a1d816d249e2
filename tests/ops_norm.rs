//! LayerNorm (ONNX and channel-wise), BatchNorm, Softmax and ArgMax on the GPU against their
//! CPU twins, plus analytic checks.
mod common;
use bevrt::internals::ops::argmax::ArgMax;
use bevrt::internals::ops::norm::{BatchNorm, ChannelLayerNorm, LayerNorm};
use bevrt::internals::ops::softmax::Softmax;
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

const SHAPES: [&[usize]; 10] = [
    &[1],
    &[7, 13],
    &[2, 3, 5, 9],
    &[1, 1, 1, 1],
    &[3, 1, 17, 4],
    &[2, 6, 31, 33],
    // rows of whole vec4s (layernorm_v4.wgsl on the trailing axes): token rows of 32 and 512;
    // on 8-lane subgroups (`main_sg`) rows and vec4s that fill no whole subgroup or 8-vec4
    // step (6 rows of 2 vec4s, 13 of 11, 21 of 24)
    &[5, 16, 32],
    &[2, 3, 8],
    &[13, 44],
    &[3, 7, 96],
];

fn scaled(rng: &mut Rng, shape: &[usize], k: f32, offset: f32) -> Tensor {
    let mut t = rng.tensor(shape);
    for v in &mut t.data {
        *v = *v * k + offset;
    }
    t
}

#[test]
fn softmax_matches_cpu_twin_on_every_axis() {
    let ctx = ctx();
    let mut rng = Rng::new(21);
    for shape in SHAPES {
        // large offset: a naive exp would overflow; the max subtraction keeps it finite
        let x = scaled(&mut rng, shape, 8.0, 60.0);
        let gx = ctx.upload(&x).unwrap();
        let r = shape.len() as i64;
        for axis in -r..r {
            for log in [false, true] {
                for coerce_2d in [false, true] {
                    let op = Softmax {
                        axis,
                        log,
                        coerce_2d,
                    };
                    let got = ctx.download(&run(&ctx, &op, &[&gx]).unwrap()[0]).unwrap();
                    let want = &op.cpu(&[&x]).unwrap()[0];
                    assert!(
                        got.data.iter().all(|v| v.is_finite()),
                        "{op:?} {shape:?}: non-finite"
                    );
                    assert_close(&format!("{op:?} {shape:?}"), &got.data, &want.data, 1e-4);
                }
            }
        }
    }
}

#[test]
fn softmax_vec4_rows_with_infinities_match_cpu_twin() {
    // -inf (masked) entries, leading and in a row's middle, through the vec4 entries' online
    // maximum (along rows of 8 and across 4 rows of the middle axis)
    let ctx = ctx();
    let mut x = Rng::new(5).tensor(&[2, 3, 8]);
    for i in [0, 1, 9, 12, 13, 30, 47] {
        x.data[i] = f32::NEG_INFINITY;
    }
    let gx = ctx.upload(&x).unwrap();
    for axis in [1, 2] {
        for log in [false, true] {
            let op = Softmax {
                log,
                ..Softmax::new(axis)
            };
            let got = ctx.download(&run(&ctx, &op, &[&gx]).unwrap()[0]).unwrap();
            let want = &op.cpu(&[&x]).unwrap()[0];
            for (g, w) in got.data.iter().zip(&want.data) {
                assert!(
                    (g == w) || (g - w).abs() <= 1e-5 * w.abs().max(1.0),
                    "{op:?}: got {g}, want {w}"
                );
            }
        }
    }
}

#[test]
fn softmax_rows_sum_to_one_and_match_the_formula() {
    let x = Tensor::new(vec![2, 3], vec![1.0, 2.0, 3.0, 0.0, 0.0, 1000.0]).unwrap();
    let ctx = ctx();
    let got = ctx
        .download(&run(&ctx, &Softmax::new(-1), &[&ctx.upload(&x).unwrap()]).unwrap()[0])
        .unwrap();
    let e: [f32; 3] = [(-2f32).exp(), (-1f32).exp(), 1.0];
    let s: f32 = e.iter().sum();
    let want = [e[0] / s, e[1] / s, e[2] / s, 0.0, 0.0, 1.0];
    assert_close("softmax formula", &got.data, &want, 1e-6);
}

#[test]
fn layernorm_matches_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(22);
    for shape in SHAPES {
        let x = scaled(&mut rng, shape, 3.0, 5.0); // an offset makes E[x^2]-E[x]^2 cancel badly
        let gx = ctx.upload(&x).unwrap();
        let r = shape.len() as i64;
        for axis in -r..r {
            let a = axis.rem_euclid(r) as usize;
            let norm_shape = &shape[a..];
            let (scale, bias) = (rng.tensor(norm_shape), rng.tensor(norm_shape));
            let (gs, gb) = (ctx.upload(&scale).unwrap(), ctx.upload(&bias).unwrap());
            let op = LayerNorm {
                axis,
                epsilon: 1e-5,
            };
            let got = ctx
                .download(&run(&ctx, &op, &[&gx, &gs, &gb]).unwrap()[0])
                .unwrap();
            let want = &op.cpu(&[&x, &scale, &bias]).unwrap()[0];
            assert_close(&format!("{op:?} {shape:?}"), &got.data, &want.data, 1e-4);
            let got = ctx
                .download(&run(&ctx, &op, &[&gx, &gs]).unwrap()[0])
                .unwrap();
            let want = &op.cpu(&[&x, &scale]).unwrap()[0];
            assert_close(
                &format!("{op:?} {shape:?} no bias"),
                &got.data,
                &want.data,
                1e-4,
            );
        }
    }
}

#[test]
fn layernorm_output_has_zero_mean_unit_variance() {
    let ctx = ctx();
    let x = scaled(&mut Rng::new(23), &[4, 50], 2.0, -3.0);
    let ones = Tensor::new(vec![50], vec![1.0; 50]).unwrap();
    let op = LayerNorm {
        axis: -1,
        epsilon: 0.0,
    };
    let got = ctx
        .download(
            &run(
                &ctx,
                &op,
                &[&ctx.upload(&x).unwrap(), &ctx.upload(&ones).unwrap()],
            )
            .unwrap()[0],
        )
        .unwrap();
    for row in got.data.chunks(50) {
        let mean: f32 = row.iter().sum::<f32>() / 50.0;
        let var: f32 = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / 50.0;
        assert!(
            mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-4,
            "mean {mean} var {var}"
        );
    }
}

#[test]
fn channel_layernorm_matches_cpu_twin_and_transposed_layernorm() {
    let ctx = ctx();
    let mut rng = Rng::new(24);
    for [n, c, h, w] in [[1, 1, 1, 1], [2, 5, 7, 13], [1, 16, 9, 4], [3, 3, 1, 1]] {
        let x = scaled(&mut rng, &[n, c, h, w], 2.0, 1.0);
        let (scale, bias) = (rng.tensor(&[c]), rng.tensor(&[c]));
        let op = ChannelLayerNorm { epsilon: 1e-6 };
        let (gx, gs, gb) = (
            ctx.upload(&x).unwrap(),
            ctx.upload(&scale).unwrap(),
            ctx.upload(&bias).unwrap(),
        );
        let got = ctx
            .download(&run(&ctx, &op, &[&gx, &gs, &gb]).unwrap()[0])
            .unwrap();
        let want = &op.cpu(&[&x, &scale, &bias]).unwrap()[0];
        assert_close(
            &format!("ChannelLayerNorm {:?}", x.shape),
            &got.data,
            &want.data,
            1e-4,
        );
        // Independent reference: NHWC LayerNorm over the last axis, transposed back.
        let mut nhwc = vec![0f32; x.numel()];
        for (i, v) in nhwc.iter_mut().enumerate() {
            let (ch, pix) = (i % c, i / c);
            let (b, p) = (pix / (h * w), pix % (h * w));
            *v = x.data[(b * c + ch) * h * w + p];
        }
        let t = Tensor::new(vec![n, h, w, c], nhwc).unwrap();
        let ln = &LayerNorm {
            axis: -1,
            epsilon: 1e-6,
        }
        .cpu(&[&t, &scale, &bias])
        .unwrap()[0];
        for (i, v) in ln.data.iter().enumerate() {
            let (ch, pix) = (i % c, i / c);
            let (b, p) = (pix / (h * w), pix % (h * w));
            let g = got.data[(b * c + ch) * h * w + p];
            assert!(
                (g - v).abs() <= 1e-4 * v.abs().max(1.0),
                "NHWC reference at {i}: {g} vs {v}"
            );
        }
    }
}

#[test]
fn batchnorm_matches_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(25);
    for shape in [&[1, 1][..], &[2, 3, 7, 13], &[1, 5, 4], &[4, 2, 3, 3, 2]] {
        let c = shape[1];
        let x = rng.tensor(shape);
        let (s, b, m) = (rng.tensor(&[c]), rng.tensor(&[c]), rng.tensor(&[c]));
        let v = scaled(&mut rng, &[c], 0.5, 1.0); // positive variances
        let op = BatchNorm { epsilon: 1e-5 };
        let ins: Vec<_> = [&x, &s, &b, &m, &v]
            .iter()
            .map(|t| ctx.upload(t).unwrap())
            .collect();
        let refs: Vec<_> = ins.iter().collect();
        let got = ctx.download(&run(&ctx, &op, &refs).unwrap()[0]).unwrap();
        let want = &op.cpu(&[&x, &s, &b, &m, &v]).unwrap()[0];
        assert_close(&format!("BatchNorm {shape:?}"), &got.data, &want.data, 1e-5);
    }
}

#[test]
fn argmax_matches_cpu_twin_on_every_axis() {
    let ctx = ctx();
    let mut rng = Rng::new(26);
    for shape in SHAPES {
        let mut x = rng.tensor(shape);
        // coarse values make ties common, exercising first/last index selection
        for v in &mut x.data {
            *v = (*v * 3.0).round();
        }
        let gx = ctx.upload(&x).unwrap();
        let r = shape.len() as i64;
        for axis in -r..r {
            for keepdims in [true, false] {
                for select_last_index in [false, true] {
                    for min in [false, true] {
                        let op = ArgMax {
                            axis,
                            keepdims,
                            select_last_index,
                            min,
                        };
                        let y = run(&ctx, &op, &[&gx]).unwrap().remove(0);
                        assert_eq!(y.dtype, bevrt::tensor::DType::U32);
                        let got: Vec<f32> = ctx
                            .download_u32(&y)
                            .unwrap()
                            .iter()
                            .map(|&v| v as f32)
                            .collect();
                        let want = &op.cpu(&[&x]).unwrap()[0];
                        assert_eq!(y.shape, want.shape, "{op:?} {shape:?}");
                        assert_eq!(got, want.data, "{op:?} {shape:?}");
                    }
                }
            }
        }
    }
}

#[test]
fn argmax_over_channels_picks_the_class_and_first_tie() {
    let ctx = ctx();
    // [1, 3, 1, 4]: pixel 0 -> class 2, pixel 1 -> 0, pixel 2 tie of 0 and 1 -> 0, pixel 3 -> 1
    let x = Tensor::new(
        vec![1, 3, 1, 4],
        vec![0.0, 5.0, 2.0, 0.0, 1.0, 1.0, 2.0, 3.0, 3.0, -1.0, 1.0, 0.0],
    )
    .unwrap();
    let y = run(&ctx, &ArgMax::channels(), &[&ctx.upload(&x).unwrap()])
        .unwrap()
        .remove(0);
    assert_eq!(y.shape, vec![1, 1, 1, 4]);
    assert_eq!(ctx.download_u32(&y).unwrap(), vec![2, 0, 0, 1]);
}

#[test]
fn norm_ops_are_bit_identical_across_runs() {
    let ctx = ctx();
    let mut rng = Rng::new(27);
    let x = rng.tensor(&[2, 8, 16, 16]);
    let (s, b) = (rng.tensor(&[8]), rng.tensor(&[8]));
    let (gx, gs, gb) = (
        ctx.upload(&x).unwrap(),
        ctx.upload(&s).unwrap(),
        ctx.upload(&b).unwrap(),
    );
    let ops: [(&dyn Op, Vec<&bevrt::tensor::GpuTensor>); 2] = [
        (&ChannelLayerNorm { epsilon: 1e-5 }, vec![&gx, &gs, &gb]),
        (&Softmax::new(1), vec![&gx]),
    ];
    for (op, ins) in ops {
        let a = ctx.download(&run(&ctx, op, &ins).unwrap()[0]).unwrap();
        let b = ctx.download(&run(&ctx, op, &ins).unwrap()[0]).unwrap();
        assert_eq!(a.data, b.data, "{}", op.name());
    }
}

#[test]
fn bad_calls_are_errors_naming_the_tensor() {
    let e = Softmax::new(3)
        .output_shapes(&[&[2, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("Softmax") && e.contains("axis 3"), "{e}");
    let e = LayerNorm {
        axis: -1,
        epsilon: 1e-5,
    }
    .output_shapes(&[&[2, 3], &[4]])
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("LayerNormalization")
            && e.contains("scale")
            && e.contains("[3]")
            && e.contains("[4]"),
        "{e}"
    );
    let e = ChannelLayerNorm { epsilon: 1e-5 }
        .output_shapes(&[&[2, 3, 4, 4], &[3], &[2]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("bias") && e.contains("[2]"), "{e}");
    let e = ChannelLayerNorm { epsilon: 1e-5 }
        .output_shapes(&[&[2, 3, 4], &[3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("4-D"), "{e}");
    let e = BatchNorm { epsilon: 1e-5 }
        .output_shapes(&[&[2, 3, 4], &[3], &[3], &[2], &[3]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("BatchNormalization") && e.contains("mean"),
        "{e}"
    );
    let e = ArgMax::channels()
        .output_shapes(&[&[2, 0, 4, 4]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("ArgMax") && e.contains("zero-sized"), "{e}");
    let e = ArgMax {
        axis: -5,
        ..ArgMax::channels()
    }
    .output_shapes(&[&[2, 3, 4, 4]])
    .unwrap_err()
    .to_string();
    assert!(e.contains("axis -5"), "{e}");
}
