//! Windowed multi-head self-attention on the GPU against its CPU twin, plus analytic checks.
mod common;
use bevrt::internals::ops::attention::WindowAttention;
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::{GpuTensor, Tensor};
use common::*;

struct Weights {
    w_qkv: Tensor,
    b_qkv: Tensor,
    w_out: Tensor,
    b_out: Tensor,
}

fn weights(rng: &mut Rng, c: usize) -> Weights {
    let mut w_qkv = rng.tensor(&[3 * c, c]);
    // larger q/k weights give peaked softmaxes, so a wrong key set shows up clearly
    for v in &mut w_qkv.data[..2 * c * c] {
        *v *= 2.0;
    }
    Weights {
        w_qkv,
        b_qkv: rng.tensor(&[3 * c]),
        w_out: rng.tensor(&[c, c]),
        b_out: rng.tensor(&[c]),
    }
}

fn gpu_run(op: &WindowAttention, x: &Tensor, w: &Weights) -> Tensor {
    let ctx = ctx();
    let g: Vec<GpuTensor> = [x, &w.w_qkv, &w.b_qkv, &w.w_out, &w.b_out]
        .iter()
        .map(|t| ctx.upload(t).unwrap())
        .collect();
    ctx.download(&run(&ctx, op, &g.iter().collect::<Vec<_>>()).unwrap()[0])
        .unwrap()
}

fn cpu_run(op: &WindowAttention, x: &Tensor, w: &Weights) -> Tensor {
    op.cpu(&[x, &w.w_qkv, &w.b_qkv, &w.w_out, &w.b_out])
        .unwrap()
        .remove(0)
}

#[test]
fn window_attention_matches_cpu_twin() {
    let mut rng = Rng::new(41);
    // (N, C, H, W, window, shift, heads): windows 4 and 8, with and without shift, sizes that
    // are and are not multiples of the window, 1/2/4 heads, head dims 1..40
    let cases = [
        (1, 4, 8, 8, 4, 0, 1),
        (2, 8, 8, 8, 4, 2, 2),
        (1, 8, 7, 13, 4, 0, 4),
        (1, 8, 7, 13, 4, 2, 2),
        (2, 16, 16, 16, 8, 0, 4),
        (1, 16, 16, 16, 8, 4, 2),
        (1, 12, 13, 19, 8, 3, 4),
        (1, 4, 1, 1, 4, 0, 1),
        (1, 4, 3, 10, 4, 1, 1), // H smaller than the window: only W is shifted
        (1, 80, 9, 6, 4, 2, 2), // head dim 40: two output chunks
        (1, 2, 5, 5, 1, 0, 2),  // window 1: each token attends only to itself; head dim 1
        (1, 136, 5, 6, 4, 1, 1), // head dim 136: q beyond the register cache, five chunks
    ];
    for (n, c, h, w, window, shift, heads) in cases {
        let x = rng.tensor(&[n, c, h, w]);
        let wt = weights(&mut rng, c);
        for swin_mask in [true, false] {
            if shift == 0 && !swin_mask {
                continue;
            }
            let op = WindowAttention {
                window,
                shift,
                heads,
                swin_mask,
            };
            let got = gpu_run(&op, &x, &wt);
            let want = cpu_run(&op, &x, &wt);
            assert_eq!(got.shape, x.shape);
            assert_close(
                &format!("{op:?} x {:?}", x.shape),
                &got.data,
                &want.data,
                1e-4,
            );
        }
    }
}

/// Independent reference for the no-shift case: plain full attention within each window,
/// computed per window as a tiny dense problem over the projected tokens.
#[test]
fn one_window_covering_the_map_is_full_attention() {
    let mut rng = Rng::new(42);
    let (c, h, w) = (4, 3, 5);
    let x = rng.tensor(&[1, c, h, w]);
    let wt = weights(&mut rng, c);
    let op = WindowAttention::new(8, 0, 1);
    let got = gpu_run(&op, &x, &wt);
    // dense single-head attention over all 15 tokens (padding excluded by construction)
    let hw = h * w;
    let proj = |wm: &[f32], b: &[f32], src: &[f32], rows: usize| -> Vec<f32> {
        (0..rows * hw)
            .map(|i| {
                (0..c)
                    .map(|k| wm[(i / hw) * c + k] * src[k * hw + i % hw])
                    .sum::<f32>()
                    + b[i / hw]
            })
            .collect()
    };
    let qkv = proj(&wt.w_qkv.data, &wt.b_qkv.data, &x.data, 3 * c);
    let mut o = vec![0f32; c * hw];
    for qt in 0..hw {
        let s: Vec<f32> = (0..hw)
            .map(|kt| {
                (0..c)
                    .map(|j| qkv[j * hw + qt] * qkv[(c + j) * hw + kt])
                    .sum::<f32>()
                    / (c as f32).sqrt()
            })
            .collect();
        let m = s.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = s.iter().map(|v| (v - m).exp()).collect();
        let z: f32 = e.iter().sum();
        for j in 0..c {
            o[j * hw + qt] = (0..hw)
                .map(|kt| e[kt] * qkv[(2 * c + j) * hw + kt])
                .sum::<f32>()
                / z;
        }
    }
    let want = proj(&wt.w_out.data, &wt.b_out.data, &o, c);
    assert_close("full attention", &got.data, &want, 1e-4);
}

#[test]
fn window_one_reduces_to_two_projections() {
    // a 1x1 window: softmax over one key is 1, so y = W_out (W_v x + b_v) + b_out
    let mut rng = Rng::new(43);
    let (c, h, w) = (4, 3, 7);
    let x = rng.tensor(&[1, c, h, w]);
    let wt = weights(&mut rng, c);
    let got = gpu_run(&WindowAttention::new(1, 0, 2), &x, &wt);
    let hw = h * w;
    for o in 0..c {
        for p in 0..hw {
            let v = |j: usize| {
                (0..c)
                    .map(|k| wt.w_qkv.data[(2 * c + j) * c + k] * x.data[k * hw + p])
                    .sum::<f32>()
                    + wt.b_qkv.data[2 * c + j]
            };
            let want =
                (0..c).map(|j| wt.w_out.data[o * c + j] * v(j)).sum::<f32>() + wt.b_out.data[o];
            assert!(
                (got.data[o * hw + p] - want).abs() < 1e-4,
                "({o},{p}): {} vs {want}",
                got.data[o * hw + p]
            );
        }
    }
}

#[test]
fn shift_without_mask_equals_rolled_unshifted_attention() {
    // Without the mask, shifted attention = roll(-s), plain windows, roll(+s).
    let mut rng = Rng::new(44);
    let (c, h, w, s) = (8, 8, 12, 2);
    let x = rng.tensor(&[1, c, h, w]);
    let wt = weights(&mut rng, c);
    let shifted = gpu_run(
        &WindowAttention {
            window: 4,
            shift: s,
            heads: 2,
            swin_mask: false,
        },
        &x,
        &wt,
    );
    let roll = |t: &Tensor, by: isize| -> Tensor {
        let mut out = t.clone();
        for ch in 0..c {
            for r in 0..h {
                for col in 0..w {
                    let (sr, sc) = (
                        (r as isize + by).rem_euclid(h as isize) as usize,
                        (col as isize + by).rem_euclid(w as isize) as usize,
                    );
                    out.data[(ch * h + r) * w + col] = t.data[(ch * h + sr) * w + sc];
                }
            }
        }
        out
    };
    let plain = gpu_run(&WindowAttention::new(4, 0, 2), &roll(&x, s as isize), &wt);
    assert_close(
        "roll equivalence",
        &shifted.data,
        &roll(&plain, -(s as isize)).data,
        1e-4,
    );
}

#[test]
fn attention_is_bit_identical_across_runs() {
    let mut rng = Rng::new(45);
    let x = rng.tensor(&[2, 16, 12, 12]);
    let wt = weights(&mut rng, 16);
    let op = WindowAttention::new(8, 4, 4);
    assert_eq!(gpu_run(&op, &x, &wt).data, gpu_run(&op, &x, &wt).data);
}

#[test]
fn bad_calls_are_errors_naming_the_tensor() {
    let op = WindowAttention::new(4, 0, 2);
    let good: [&[usize]; 5] = [&[1, 8, 6, 6], &[24, 8], &[24], &[8, 8], &[8]];
    assert!(op.output_shapes(&good).is_ok());
    let mut bad = good;
    bad[1] = &[24, 7];
    let e = op.output_shapes(&bad).unwrap_err().to_string();
    assert!(
        e.contains("WindowAttention")
            && e.contains("w_qkv")
            && e.contains("[24, 8]")
            && e.contains("[24, 7]"),
        "{e}"
    );
    let mut bad = good;
    bad[4] = &[9];
    let e = op.output_shapes(&bad).unwrap_err().to_string();
    assert!(e.contains("b_out"), "{e}");
    let e = WindowAttention::new(4, 0, 3)
        .output_shapes(&good)
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 heads") && e.contains("8 channels"), "{e}");
    let e = WindowAttention::new(4, 4, 2)
        .output_shapes(&good)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shift 4"), "{e}");
    let e = WindowAttention::new(0, 0, 2)
        .output_shapes(&good)
        .unwrap_err()
        .to_string();
    assert!(e.contains("window"), "{e}");
    let mut bad = good;
    bad[0] = &[1, 8, 6];
    let e = op.output_shapes(&bad).unwrap_err().to_string();
    assert!(e.contains("`x`") && e.contains("4-D"), "{e}");
    let e = op.output_shapes(&good[..4]).unwrap_err().to_string();
    assert!(e.contains("expected 5 inputs"), "{e}");
}

/// Swin's shifted-window attention as torchvision computes it, from torch
/// (tests/fixtures/gen_attention_torch.py): roll direction, window partition, head split and
/// the shifted-window mask must all agree.
#[test]
fn window_attention_matches_torch_swin() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/attention_torch.json"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let vals = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_f64().unwrap() as f32)
            .collect()
    };
    let cases = doc["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 4);
    for case in cases {
        let shape: Vec<usize> = case["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        let c = shape[1];
        let x = Tensor::new(shape.clone(), vals(&case["x"])).unwrap();
        let wt = Weights {
            w_qkv: Tensor::new(vec![3 * c, c], vals(&case["w_qkv"])).unwrap(),
            b_qkv: Tensor::new(vec![3 * c], vals(&case["b_qkv"])).unwrap(),
            w_out: Tensor::new(vec![c, c], vals(&case["w_out"])).unwrap(),
            b_out: Tensor::new(vec![c], vals(&case["b_out"])).unwrap(),
        };
        let u = |k: &str| case[k].as_u64().unwrap() as usize;
        let op = WindowAttention::new(u("window"), u("shift"), u("heads"));
        let want = vals(&case["y"]);
        assert_close(
            &format!("torch {op:?} {shape:?} (GPU)"),
            &gpu_run(&op, &x, &wt).data,
            &want,
            1e-4,
        );
        assert_close(
            &format!("torch {op:?} {shape:?} (CPU twin)"),
            &cpu_run(&op, &x, &wt).data,
            &want,
            1e-4,
        );
    }
}

#[test]
fn window_over_the_workgroup_limit_is_an_error() {
    let ctx = ctx();
    let limit = ctx
        .limits
        .max_compute_invocations_per_workgroup
        .min(ctx.limits.max_compute_workgroup_size_x) as usize;
    let window = (limit as f64).sqrt() as usize + 1;
    let mut rng = Rng::new(46);
    let x = rng.tensor(&[1, 4, 2, 2]);
    let wt = weights(&mut rng, 4);
    let g: Vec<GpuTensor> = [&x, &wt.w_qkv, &wt.b_qkv, &wt.w_out, &wt.b_out]
        .iter()
        .map(|t| ctx.upload(t).unwrap())
        .collect();
    let e = match run(
        &ctx,
        &WindowAttention::new(window, 0, 1),
        &g.iter().collect::<Vec<_>>(),
    ) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("window {window} should exceed the limit {limit}"),
    };
    assert!(
        e.contains("WindowAttention") && e.contains(&format!("window {window}")),
        "{e}"
    );
}
