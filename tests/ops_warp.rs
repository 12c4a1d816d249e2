//! IPM warp and GridSample on the GPU against their CPU twins, plus analytic geometry checks.
mod common;
use bevrt::internals::ops::warp::{ipm_source, unnormalize, GridSample, Interp, IpmWarp, Padding};
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

const MODES: [Interp; 3] = [Interp::Bilinear, Interp::Nearest, Interp::Bicubic];
const PADS: [Padding; 3] = [Padding::Zeros, Padding::Border, Padding::Reflection];

/// A random homography near `scale * identity` with some perspective (third row positive near
/// the output, so most cells are in front of the camera, some behind).
fn homography(rng: &mut Rng, scale: f32) -> Vec<f32> {
    let mut h: Vec<f32> = (0..9).map(|_| rng.uniform() * 0.4).collect();
    h[0] += scale;
    h[4] += scale;
    h[8] += 1.0;
    h
}

/// Nearest sampling is discontinuous at half-pixel positions: GPU and CPU may round a position
/// that lies within float noise of x.5 differently. Those cells are masked out of the comparison.
fn near_tie(ix: f32) -> bool {
    let f = ix - ix.floor();
    (f - 0.5).abs() < 1e-3
}

fn compare_masked(case: &str, got: &[f32], want: &[f32], mask: &[bool]) {
    let keep: Vec<usize> = (0..got.len()).filter(|&i| !mask[i]).collect();
    let g: Vec<f32> = keep.iter().map(|&i| got[i]).collect();
    let w: Vec<f32> = keep.iter().map(|&i| want[i]).collect();
    assert!(
        keep.len() * 10 >= got.len() * 9,
        "{case}: too many masked cells"
    );
    assert_close(case, &g, &w, 1e-4);
}

#[test]
fn ipm_warp_matches_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(11);
    // (B, C, Hi, Wi, Hb, Wb)
    let shapes = [
        (1, 1, 1, 1, 1, 1),
        (4, 3, 7, 13, 9, 5),
        (2, 5, 16, 32, 24, 20),
        (1, 2, 13, 7, 1, 17),
    ];
    for (b, c, hi, wi, ho, wo) in shapes {
        let x = rng.tensor(&[b, c, hi, wi]);
        let hs: Vec<f32> = (0..b).flat_map(|_| homography(&mut rng, 1.3)).collect();
        let h = Tensor::new(vec![b, 3, 3], hs).unwrap();
        let (gx, gh) = (ctx.upload(&x).unwrap(), ctx.upload(&h).unwrap());
        for mode in MODES {
            for align in [false, true] {
                let op = IpmWarp {
                    out_h: ho,
                    out_w: wo,
                    mode,
                    padding: Padding::Zeros,
                    align_corners: align,
                };
                let got = ctx
                    .download(&run(&ctx, &op, &[&gx, &gh]).unwrap()[0])
                    .unwrap();
                let want = &op.cpu(&[&x, &h]).unwrap()[0];
                assert_eq!(got.shape, vec![b, c, ho, wo]);
                let case = format!("{op:?} x {:?}", x.shape);
                if mode == Interp::Nearest {
                    // mask per (batch, cell): same for every channel
                    let mut mask = vec![false; b * c * ho * wo];
                    for n in 0..b {
                        for row in 0..ho {
                            for col in 0..wo {
                                if let Some((u, v)) =
                                    ipm_source(&h.data[n * 9..][..9], col, row, wo, ho, align)
                                {
                                    let tie = near_tie(unnormalize(u, wi, align))
                                        || near_tie(unnormalize(v, hi, align));
                                    for ch in 0..c {
                                        mask[((n * c + ch) * ho + row) * wo + col] = tie;
                                    }
                                }
                            }
                        }
                    }
                    compare_masked(&case, &got.data, &want.data, &mask);
                } else {
                    assert_close(&case, &got.data, &want.data, 1e-4);
                }
            }
        }
    }
}

#[test]
fn ipm_warp_one_homography_serves_all_batches() {
    let ctx = ctx();
    let mut rng = Rng::new(12);
    let x = rng.tensor(&[3, 2, 10, 12]);
    let h1 = homography(&mut rng, 1.0);
    let one = Tensor::new(vec![1, 3, 3], h1.clone()).unwrap();
    let many = Tensor::new(vec![3, 3, 3], [h1.clone(), h1.clone(), h1].concat()).unwrap();
    let op = IpmWarp::new(8, 11);
    let gx = ctx.upload(&x).unwrap();
    let a = ctx
        .download(&run(&ctx, &op, &[&gx, &ctx.upload(&one).unwrap()]).unwrap()[0])
        .unwrap();
    let b = ctx
        .download(&run(&ctx, &op, &[&gx, &ctx.upload(&many).unwrap()]).unwrap()[0])
        .unwrap();
    assert_eq!(a.data, b.data);
    assert_close(
        "broadcast H",
        &a.data,
        &op.cpu(&[&x, &one]).unwrap()[0].data,
        1e-4,
    );
}

#[test]
fn identity_homography_reproduces_the_input() {
    let ctx = ctx();
    let x = Rng::new(13).tensor(&[2, 3, 7, 13]);
    let id = Tensor::new(
        vec![1, 3, 3],
        vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    )
    .unwrap();
    let (gx, gh) = (ctx.upload(&x).unwrap(), ctx.upload(&id).unwrap());
    for mode in MODES {
        for align in [false, true] {
            let op = IpmWarp {
                out_h: 7,
                out_w: 13,
                mode,
                padding: Padding::Zeros,
                align_corners: align,
            };
            let got = ctx
                .download(&run(&ctx, &op, &[&gx, &gh]).unwrap()[0])
                .unwrap();
            assert_close(
                &format!("identity {mode:?} align={align}"),
                &got.data,
                &x.data,
                1e-5,
            );
        }
    }
}

#[test]
fn translation_shifts_by_a_known_amount() {
    // u = x + 2 * 2 / W moves the sample two input pixels right: out[.., c] = in[.., c + 2],
    // and the last two columns read outside (0 with zero padding, the border with border padding).
    let ctx = ctx();
    let (hi, wi) = (5usize, 8usize);
    let x = Rng::new(14).tensor(&[1, 2, hi, wi]);
    let dx = 2.0 * 2.0 / wi as f32;
    let dy = -2.0 * 1.0 / hi as f32; // one row up: out[r] = in[r - 1]
    let h = Tensor::new(vec![3, 3], vec![1.0, 0.0, dx, 0.0, 1.0, dy, 0.0, 0.0, 1.0]).unwrap();
    let (gx, gh) = (ctx.upload(&x).unwrap(), ctx.upload(&h).unwrap());
    for (mode, padding) in [
        (Interp::Bilinear, Padding::Zeros),
        (Interp::Nearest, Padding::Zeros),
        (Interp::Bilinear, Padding::Border),
    ] {
        let op = IpmWarp {
            out_h: hi,
            out_w: wi,
            mode,
            padding,
            align_corners: false,
        };
        let got = ctx
            .download(&run(&ctx, &op, &[&gx, &gh]).unwrap()[0])
            .unwrap();
        for c in 0..2 {
            for r in 0..hi {
                for col in 0..wi {
                    let (sr, sc) = (r as isize - 1, col + 2);
                    let want = match padding {
                        Padding::Border => x.at4(0, c, sr.max(0) as usize, sc.min(wi - 1)),
                        _ if sr < 0 || sc >= wi => 0.0,
                        _ => x.at4(0, c, sr as usize, sc),
                    };
                    let g = got.at4(0, c, r, col);
                    assert!(
                        (g - want).abs() < 1e-5,
                        "{mode:?} {padding:?} ({c},{r},{col}): got {g}, want {want}"
                    );
                }
            }
        }
    }
}

#[test]
fn cells_behind_the_camera_read_zero() {
    let ctx = ctx();
    let x = Tensor::new(vec![1, 1, 4, 4], vec![1.0; 16]).unwrap();
    // third row (0, 0, -1): p.z = -1 everywhere, even though p.x/p.z, p.y/p.z are inside
    let h = Tensor::new(
        vec![1, 3, 3],
        vec![-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0],
    )
    .unwrap();
    // third row (0, 1, 0): p.z = y, so the top half (y < 0) is behind, the bottom half in front
    let half = Tensor::new(
        vec![1, 3, 3],
        vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    )
    .unwrap();
    let gx = ctx.upload(&x).unwrap();
    for mode in MODES {
        let op = IpmWarp {
            out_h: 6,
            out_w: 5,
            mode,
            padding: Padding::Border,
            align_corners: false,
        };
        let got = ctx
            .download(&run(&ctx, &op, &[&gx, &ctx.upload(&h).unwrap()]).unwrap()[0])
            .unwrap();
        assert!(
            got.data.iter().all(|&v| v == 0.0),
            "{mode:?}: {:?}",
            got.data
        );
        let got = ctx
            .download(&run(&ctx, &op, &[&gx, &ctx.upload(&half).unwrap()]).unwrap()[0])
            .unwrap();
        for r in 0..6 {
            for c in 0..5 {
                let want = if r >= 3 { 1.0 } else { 0.0 };
                assert!(
                    (got.at4(0, 0, r, c) - want).abs() < 1e-5,
                    "{mode:?} half ({r},{c}): {}",
                    got.at4(0, 0, r, c)
                );
            }
        }
    }
}

#[test]
fn nearest_on_exact_positions_and_ties_round_to_even() {
    let ctx = ctx();
    let (hi, wi) = (3usize, 6usize);
    let x = Tensor::new(vec![1, 1, hi, wi], (0..hi * wi).map(|v| v as f32).collect()).unwrap();
    // Grid in pixels, align_corners = true (x = 2 px / (W - 1) - 1 is exact for these values):
    // integer positions read that pixel; 0.5 and 2.5 round to the even 0 and 2, 1.5 to 2.
    let pts: [(f32, f32, f32); 6] = [
        (0.0, 0.0, 0.0),
        (5.0, 2.0, 17.0),
        (3.0, 1.0, 9.0),
        (0.5, 0.0, 0.0),
        (1.5, 1.0, 8.0),
        (2.5, 2.0, 14.0),
    ];
    let mut g = Vec::new();
    for (px, py, _) in pts {
        g.push(px * 2.0 / (wi - 1) as f32 - 1.0);
        g.push(py * 2.0 / (hi - 1) as f32 - 1.0);
    }
    let grid = Tensor::new(vec![1, 1, pts.len(), 2], g).unwrap();
    let op = GridSample {
        mode: Interp::Nearest,
        padding: Padding::Zeros,
        align_corners: true,
    };
    let got = ctx
        .download(
            &run(
                &ctx,
                &op,
                &[&ctx.upload(&x).unwrap(), &ctx.upload(&grid).unwrap()],
            )
            .unwrap()[0],
        )
        .unwrap();
    let want: Vec<f32> = pts.iter().map(|p| p.2).collect();
    assert_eq!(got.data, want);
    assert_eq!(op.cpu(&[&x, &grid]).unwrap()[0].data, want);
}

#[test]
fn grid_sample_matches_cpu_twin() {
    let ctx = ctx();
    let mut rng = Rng::new(15);
    // (N, C, H, W, Hout, Wout)
    let shapes = [
        (1, 1, 1, 1, 1, 1),
        (2, 3, 7, 13, 5, 9),
        (1, 4, 13, 7, 11, 3),
        (3, 2, 2, 3, 8, 8),
    ];
    for (n, c, h, w, ho, wo) in shapes {
        let x = rng.tensor(&[n, c, h, w]);
        let mut grid = rng.tensor(&[n, ho, wo, 2]);
        for v in &mut grid.data {
            *v *= 1.4; // some positions outside [-1, 1] exercise the padding modes
        }
        let (gx, gg) = (ctx.upload(&x).unwrap(), ctx.upload(&grid).unwrap());
        for mode in MODES {
            for padding in PADS {
                for align in [false, true] {
                    let op = GridSample {
                        mode,
                        padding,
                        align_corners: align,
                    };
                    let got = ctx
                        .download(&run(&ctx, &op, &[&gx, &gg]).unwrap()[0])
                        .unwrap();
                    let want = &op.cpu(&[&x, &grid]).unwrap()[0];
                    assert_eq!(got.shape, vec![n, c, ho, wo]);
                    let case = format!("{op:?} x {:?}", x.shape);
                    if mode == Interp::Nearest {
                        let mask: Vec<bool> = (0..n * c * ho * wo)
                            .map(|i| {
                                let (b, pix) = (i / (c * ho * wo), i % (ho * wo));
                                let gi = (b * ho * wo + pix) * 2;
                                // reflection maps ties to ties, so checking the raw index suffices
                                near_tie(unnormalize(grid.data[gi], w, align))
                                    || near_tie(unnormalize(grid.data[gi + 1], h, align))
                            })
                            .collect();
                        compare_masked(&case, &got.data, &want.data, &mask);
                    } else {
                        assert_close(&case, &got.data, &want.data, 1e-4);
                    }
                }
            }
        }
    }
}

#[test]
fn warps_are_bit_identical_across_runs() {
    let ctx = ctx();
    let mut rng = Rng::new(16);
    let x = rng.tensor(&[4, 3, 20, 30]);
    let h = Tensor::new(
        vec![4, 3, 3],
        (0..4).flat_map(|_| homography(&mut rng, 1.1)).collect(),
    )
    .unwrap();
    let (gx, gh) = (ctx.upload(&x).unwrap(), ctx.upload(&h).unwrap());
    let op = IpmWarp::new(25, 17);
    let a = ctx
        .download(&run(&ctx, &op, &[&gx, &gh]).unwrap()[0])
        .unwrap();
    let b = ctx
        .download(&run(&ctx, &op, &[&gx, &gh]).unwrap()[0])
        .unwrap();
    assert_eq!(a.data, b.data);
}

#[test]
fn bad_shapes_are_errors_naming_the_tensor() {
    let op = IpmWarp::new(4, 4);
    let e = op
        .output_shapes(&[&[2, 3, 5, 5], &[3, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("IpmWarp") && e.contains("homography") && e.contains("[3, 3, 3]"),
        "{e}"
    );
    let e = op
        .output_shapes(&[&[2, 3, 5], &[2, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("`x`") && e.contains("4-D"), "{e}");
    let e = op
        .output_shapes(&[&[2, 0, 5, 5], &[2, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("zero-sized"), "{e}");
    let e = IpmWarp::new(0, 4)
        .output_shapes(&[&[2, 3, 5, 5], &[2, 3, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("output size"), "{e}");
    let gs = GridSample {
        mode: Interp::Bilinear,
        padding: Padding::Zeros,
        align_corners: false,
    };
    let e = gs
        .output_shapes(&[&[2, 3, 5, 5], &[2, 4, 4, 3]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("grid") && e.contains("[2, Hout, Wout, 2]"),
        "{e}"
    );
    let e = gs.output_shapes(&[&[2, 3, 5, 5]]).unwrap_err().to_string();
    assert!(e.contains("expected 2 inputs"), "{e}");
}

/// torch.nn.functional.grid_sample outputs (tests/fixtures/gen_warp_torch.py) for every mode,
/// padding and align_corners, and for the IPM warp built as grid_sample of a projected grid.
#[test]
fn warps_match_torch_grid_sample() {
    let ctx = ctx();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/warp_torch.json"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let vec_of = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_f64().unwrap() as f32)
            .collect()
    };
    let dims = |v: &serde_json::Value| -> Vec<usize> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_u64().unwrap() as usize)
            .collect()
    };
    let x = Tensor::new(dims(&doc["x_shape"]), vec_of(&doc["x"])).unwrap();
    let grid = Tensor::new(dims(&doc["grid_shape"]), vec_of(&doc["grid"])).unwrap();
    let h = Tensor::new(vec![2, 3, 3], vec_of(&doc["h"])).unwrap();
    let (gx, gg, gh) = (
        ctx.upload(&x).unwrap(),
        ctx.upload(&grid).unwrap(),
        ctx.upload(&h).unwrap(),
    );
    let cases = doc["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 22);
    for case in cases {
        let mode = match case["mode"].as_str().unwrap() {
            "bilinear" => Interp::Bilinear,
            "nearest" => Interp::Nearest,
            _ => Interp::Bicubic,
        };
        let padding = match case["padding"].as_str().unwrap() {
            "zeros" => Padding::Zeros,
            "border" => Padding::Border,
            _ => Padding::Reflection,
        };
        let align_corners = case["align_corners"].as_bool().unwrap();
        let want = vec_of(&case["y"]);
        let (op, inputs, cpu_inputs): (Box<dyn Op>, [&bevrt::tensor::GpuTensor; 2], [&Tensor; 2]) =
            if case["kind"] == "grid" {
                (
                    Box::new(GridSample {
                        mode,
                        padding,
                        align_corners,
                    }),
                    [&gx, &gg],
                    [&x, &grid],
                )
            } else {
                let (out_h, out_w) = (
                    case["out_h"].as_u64().unwrap() as usize,
                    case["out_w"].as_u64().unwrap() as usize,
                );
                (
                    Box::new(IpmWarp {
                        out_h,
                        out_w,
                        mode,
                        padding,
                        align_corners,
                    }),
                    [&gx, &gh],
                    [&x, &h],
                )
            };
        let name = format!(
            "torch {} {mode:?} {padding:?} align={align_corners}",
            case["kind"]
        );
        let got = ctx
            .download(&run(&ctx, op.as_ref(), &inputs).unwrap()[0])
            .unwrap();
        assert_close(&format!("{name} (GPU)"), &got.data, &want, 1e-5);
        assert_close(
            &format!("{name} (CPU twin)"),
            &op.cpu(&cpu_inputs).unwrap()[0].data,
            &want,
            1e-5,
        );
    }
}
