//! Resize kernels against the CPU twin: the nearest 2x fast path (resize_nearest2x.wgsl) where
//! it applies, and the shapes / modes next to it that must take the general kernels.
mod common;
use bevrt::internals::ops::resize::Resize;
use bevrt::internals::ops::resize::{CoordMode, NearestMode, ResizeMode};
use bevrt::internals::ops::{run, Op};
use common::*;

fn resize(x: &[usize], out: &[usize], coord: CoordMode, nearest: NearestMode) -> Resize {
    Resize {
        mode: ResizeMode::Nearest,
        coord,
        nearest,
        scales: x
            .iter()
            .zip(out)
            .map(|(&i, &o)| o as f32 / i as f32)
            .collect(),
        roi: vec![],
        extrapolation_value: 0.0,
        cubic_coeff_a: -0.75,
        exclude_outside: false,
        out_shape: out.to_vec(),
    }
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
