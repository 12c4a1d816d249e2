//! Resize kernels against the CPU twin: the nearest 2x and bilinear 2x / 4x / 8x fast paths
//! (resize_nearest2x.wgsl, resize_linear_up.wgsl) where they apply, and the shapes / modes
//! next to them that must take the general kernels.
mod common;
use bevrt::internals::ops::resize::Resize;
use bevrt::internals::ops::resize::{CoordMode, NearestMode, ResizeMode};
use bevrt::internals::ops::{run, Op};
use common::*;

fn resize(x: &[usize], out: &[usize], coord: CoordMode, nearest: NearestMode) -> Resize {
    Resize::to_shape(ResizeMode::Nearest, (coord, nearest), x, out)
}

#[test]
fn nearest_upscales_match_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(41);
    let (asym, half) = (CoordMode::Asymmetric, CoordMode::HalfPixel);
    let (floor, round) = (NearestMode::Floor, NearestMode::RoundPreferFloor);
    for (x, out, coord, nearest, halves) in [
        // the 2x fast path: asymmetric / floor and half_pixel / round_prefer_floor read c / 2
        (vec![1, 32, 16, 32], vec![1, 32, 32, 64], asym, floor, true),
        (vec![2, 3, 5, 4], vec![2, 3, 10, 8], half, round, true),
        // not the fast path: half_pixel / floor reads 0, 0, 0, 1, .. (not c / 2), a width
        // not of whole vec4s, 3x, one axis only, channels resized
        (vec![2, 3, 5, 4], vec![2, 3, 10, 8], half, floor, false),
        (vec![1, 2, 3, 5], vec![1, 2, 6, 10], asym, floor, true),
        (vec![1, 2, 3, 4], vec![1, 2, 9, 12], asym, floor, false),
        (vec![1, 2, 3, 4], vec![1, 2, 3, 8], asym, floor, false),
        (vec![1, 2, 3, 4], vec![1, 4, 6, 8], asym, floor, false),
    ] {
        let op = resize(&x, &out, coord, nearest);
        let t = rng.tensor(&x);
        let want = op.cpu(&[&t]).unwrap().remove(0);
        let g = ctx.upload(&t).unwrap();
        let got = ctx.download(&run(&ctx, &op, &[&g]).unwrap()[0]).unwrap();
        assert_eq!(got.shape, out);
        assert_eq!(
            got.data, want.data,
            "nearest {x:?} -> {out:?} {coord:?} {nearest:?}"
        );
        // independent reference for the 2x cases: output (y, x) is input (y / 2, x / 2)
        if halves {
            for (i, v) in got.data.iter().enumerate() {
                let (ox, oy, pc) = (i % out[3], (i / out[3]) % out[2], i / (out[2] * out[3]));
                assert_eq!(*v, t.data[(pc * x[2] + oy / 2) * x[3] + ox / 2]);
            }
        }
    }
}

/// Bilinear upscale of the two trailing dims as PyTorch's interpolate(mode="bilinear",
/// align_corners=False) defines it (source (c + 0.5) / s - 0.5, clamped at 0 and n - 1), in f64:
/// the reference the 2x path is checked against, independent of the op's tap tables.
fn bilinear_reference(t: &bevrt::tensor::Tensor, out: &[usize]) -> Vec<f32> {
    let (h, w, oh, ow) = (t.shape[2], t.shape[3], out[2], out[3]);
    let tap = |c: usize, n: usize, on: usize| {
        let s = ((c as f64 + 0.5) * n as f64 / on as f64 - 0.5).clamp(0.0, (n - 1) as f64);
        let i0 = s.floor() as usize;
        (i0, (i0 + 1).min(n - 1), s - i0 as f64)
    };
    let mut y = Vec::new();
    for plane in 0..out[0] * out[1] {
        let at = |iy: usize, ix: usize| t.data[(plane * h + iy) * w + ix] as f64;
        for oy in 0..oh {
            let (y0, y1, fy) = tap(oy, h, oh);
            for ox in 0..ow {
                let (x0, x1, fx) = tap(ox, w, ow);
                let row = |iy| at(iy, x0) * (1.0 - fx) + at(iy, x1) * fx;
                y.push((row(y0) * (1.0 - fy) + row(y1) * fy) as f32);
            }
        }
    }
    y
}

#[test]
fn bilinear_upscales_match_cpu_twin_and_reference() {
    let ctx = ctx();
    let mut rng = Rng::new(42);
    let (half, torch, corners) = (
        CoordMode::HalfPixel,
        CoordMode::PytorchHalfPixel,
        CoordMode::AlignCorners,
    );
    for (x, s, coord, fast) in [
        // the fast path: half-pixel centres, whole vec4 rows (one vec4, one row: both clamps),
        // by 2, 4, 8 and 16
        (vec![1, 16, 32, 64], 2, half, true),
        (vec![1, 3, 5, 8], 16, half, true),
        (vec![2, 3, 5, 8], 2, torch, true),
        (vec![1, 2, 1, 4], 2, half, true),
        (vec![1, 4, 8, 16], 4, half, true),
        (vec![1, 2, 3, 4], 4, torch, true),
        (vec![1, 4, 4, 8], 8, half, true),
        // not: align_corners weights, a width not of whole vec4s, a factor of 3
        (vec![1, 3, 6, 8], 2, corners, false),
        (vec![1, 3, 6, 10], 2, half, false),
        (vec![1, 3, 6, 8], 3, half, false),
    ] {
        let out = vec![x[0], x[1], s * x[2], s * x[3]];
        let op = Resize {
            mode: ResizeMode::Linear,
            ..resize(&x, &out, coord, NearestMode::Floor)
        };
        let t = rng.tensor(&x);
        let want = op.cpu(&[&t]).unwrap().remove(0);
        let g = ctx.upload(&t).unwrap();
        let y = ctx.empty(&out, bevrt::DType::F32).unwrap();
        let p = op.prepare(&ctx, &[&g], &[&y]).unwrap();
        let labels: Vec<&str> = p.dispatches.iter().map(|d| d.label.as_str()).collect();
        let case = format!("linear {x:?} x{s} {coord:?}");
        assert_eq!(labels == ["Resize linear up"], fast, "{case}: {labels:?}");
        ctx.run(&p.dispatches).unwrap();
        let got = ctx.download(&y).unwrap();
        assert_close(&case, &got.data, &want.data, 1e-6);
        if coord != corners {
            assert_close(&case, &got.data, &bilinear_reference(&t, &out), 1e-6);
        }
    }
}
