//! Rows longer than llvmpipe's shader loop budget (65,535 iterations per invocation, then the
//! loops end silently): reductions run in passes and give the CPU twin's values at every kind;
//! Softmax and LayerNorm rows within the bound are right, and longer ones (and the other row
//! kernels': ArgMax, CumSum) are refused by name on llvmpipe instead of coming out wrong.
mod common;
use bevrt::internals::ops::argmax::ArgMax;
use bevrt::internals::ops::cumsum::CumSum;
use bevrt::internals::ops::norm::LayerNorm;
use bevrt::internals::ops::reduce::{Reduce, ReduceKind};
use bevrt::internals::ops::softmax::Softmax;
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

fn gpu_cpu(op: &dyn Op, inputs: &[Tensor]) -> bevrt::Result<(Tensor, Tensor)> {
    let ctx = ctx();
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let want = op.cpu(&refs).unwrap().remove(0);
    let gpu: Vec<_> = inputs.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let grefs: Vec<_> = gpu.iter().collect();
    let got = run(&ctx, op, &grefs)?;
    Ok((ctx.download(&got[0]).unwrap(), want))
}

/// Values in [0.5, 1.5): sums, products and logs stay well conditioned.
fn positive(rng: &mut Rng, shape: &[usize]) -> Tensor {
    let mut t = rng.tensor(shape);
    t.data.iter_mut().for_each(|v| *v = v.abs() + 0.5);
    t
}

#[test]
fn reductions_over_long_rows_run_in_passes() {
    let mut rng = Rng::new(21);
    // A squeeze-excite mean over a 512 x 1024 map (the vec4 row kernel), a long reduced axis
    // across rows (the vec4 column kernel), one of odd inner size (the generic kernel), and a
    // row of 3 x 2^17 values (passes of 8,192 then 48).
    let cases: Vec<(Vec<usize>, Vec<usize>)> = vec![
        (vec![1, 2, 512, 1024], vec![2, 3]),
        (vec![1 << 17, 4], vec![0]),
        (vec![1 << 17, 3], vec![0]),
        (vec![2, 3 << 17], vec![1]),
    ];
    for (shape, axes) in cases {
        let x = positive(&mut rng, &shape);
        for kind in [
            ReduceKind::Mean,
            ReduceKind::Sum,
            ReduceKind::L2,
            ReduceKind::Max,
            ReduceKind::LogSumExp,
        ] {
            let op = Reduce {
                kind,
                axes: axes.clone(),
                keepdims: true,
            };
            let (got, want) = gpu_cpu(&op, std::slice::from_ref(&x)).unwrap();
            assert_close(
                &format!("{kind:?} {shape:?} over {axes:?}"),
                &got.data,
                &want.data,
                1e-5,
            );
        }
    }
}

#[test]
fn long_softmax_and_layernorm_rows_are_right_or_refused() {
    let ctx = ctx();
    let mut rng = Rng::new(22);
    for n in [16383, 16384, 65536] {
        let x = rng.tensor(&[2, n]);
        let (got, want) = gpu_cpu(&Softmax::new(-1), std::slice::from_ref(&x)).unwrap();
        assert_close(&format!("Softmax row {n}"), &got.data, &want.data, 1e-4);
        let ln = LayerNorm {
            axis: -1,
            epsilon: 1e-5,
        };
        let inputs = [x, rng.tensor(&[n]), rng.tensor(&[n])];
        let (got, want) = gpu_cpu(&ln, &inputs).unwrap();
        assert_close(&format!("LayerNorm row {n}"), &got.data, &want.data, 1e-4);
    }
    if ctx.is_cpu() {
        // 32,771 values, no whole vec4s: the generic kernels' loops would run out.
        let x = rng.tensor(&[2, 32771]);
        let e = gpu_cpu(&Softmax::new(-1), std::slice::from_ref(&x)).expect_err("refused");
        // The other row kernels over a row of 40,000: refused by name too.
        let long = rng.tensor(&[1, 40000]);
        let argmax = ArgMax {
            axis: 1,
            keepdims: true,
            select_last_index: false,
            min: false,
        };
        let cumsum = CumSum {
            axis: 1,
            exclusive: false,
            reverse: false,
        };
        for (name, op) in [("ArgMax", &argmax as &dyn Op), ("CumSum", &cumsum)] {
            let e = gpu_cpu(op, std::slice::from_ref(&long)).expect_err("refused");
            assert!(
                e.to_string().contains(name) && e.to_string().contains("llvmpipe"),
                "{e}"
            );
        }
        assert!(
            e.to_string().contains("Softmax") && e.to_string().contains("llvmpipe"),
            "{e}"
        );
    }
}
