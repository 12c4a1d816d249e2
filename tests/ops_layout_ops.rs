//! Pad, Tile, DepthToSpace / SpaceToDepth, Trilu, GatherElements, ScatterND / ScatterElements,
//! OneHot and TopK: each GPU kernel against its CPU twin on random data (exact: these ops move
//! or select values, scatter's add/mul fold in the same order on both sides), and the twins
//! against small hand-checked cases.
mod common;
use bevrt::internals::ops::depth_to_space::DepthToSpace;
use bevrt::internals::ops::gather_elements::GatherElements;
use bevrt::internals::ops::one_hot::OneHot;
use bevrt::internals::ops::pad::{Pad, PadMode};
use bevrt::internals::ops::scatter::{scatter_targets, Reduction, Scatter, ScatterKind};
use bevrt::internals::ops::tile::Tile;
use bevrt::internals::ops::topk::TopK;
use bevrt::internals::ops::trilu::Trilu;
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::Tensor;
use common::*;

/// GPU result of `op` on `inputs` equals its CPU twin exactly; returns the twin's output.
fn gpu_eq_cpu(case: &str, op: &dyn Op, inputs: &[&Tensor]) -> Tensor {
    let ctx = ctx();
    let want = op.cpu(inputs).unwrap().remove(0);
    let g: Vec<_> = inputs.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let refs: Vec<_> = g.iter().collect();
    let out = run(&ctx, op, &refs).unwrap().remove(0);
    let got = if op.output_dtype(0) == bevrt::tensor::DType::U32 {
        let w = ctx.download_u32(&out).unwrap();
        Tensor::new(out.shape.clone(), w.iter().map(|&v| v as f32).collect()).unwrap()
    } else {
        ctx.download(&out).unwrap()
    };
    assert_eq!(got.shape, want.shape, "{case}: shape");
    if let Some(i) = (0..got.data.len()).find(|&i| got.data[i] != want.data[i]) {
        panic!(
            "{case}: element {i}: GPU {}, CPU twin {}",
            got.data[i], want.data[i]
        );
    }
    want
}

#[test]
fn pad_modes_match_cpu_twin() {
    let mut rng = Rng::new(61);
    let x = rng.tensor(&[2, 3, 4, 5]);
    for mode in [
        PadMode::Constant,
        PadMode::Reflect,
        PadMode::Edge,
        PadMode::Wrap,
    ] {
        for pads in [
            vec![0, 1, 2, 3, 1, 0, 3, 2],
            vec![0, 0, -1, 2, 0, 1, 1, -2],
            vec![1, 0, 0, 0, 0, 2, 0, 0],
        ] {
            let op = Pad {
                mode,
                pads: pads.clone(),
                value: 0.5,
            };
            gpu_eq_cpu(&format!("Pad {mode:?} {pads:?}"), &op, &[&x]);
        }
    }
    // numpy: np.pad([1, 2, 3], (2, 2), mode) for each mode
    let v = Tensor::new(vec![3], vec![1.0, 2.0, 3.0]).unwrap();
    let want: [(PadMode, [f32; 7]); 4] = [
        (PadMode::Constant, [9., 9., 1., 2., 3., 9., 9.]),
        (PadMode::Reflect, [3., 2., 1., 2., 3., 2., 1.]),
        (PadMode::Edge, [1., 1., 1., 2., 3., 3., 3.]),
        (PadMode::Wrap, [2., 3., 1., 2., 3., 1., 2.]),
    ];
    for (mode, w) in want {
        let op = Pad {
            mode,
            pads: vec![2, 2],
            value: 9.0,
        };
        assert_eq!(gpu_eq_cpu("Pad 1-D", &op, &[&v]).data, w, "{mode:?}");
    }
}

#[test]
fn tile_and_depth_space_match_cpu_twin() {
    let mut rng = Rng::new(62);
    let x = rng.tensor(&[2, 3, 1, 4]);
    for reps in [vec![1, 2, 3, 1], vec![2, 1, 1, 2], vec![1, 1, 1, 1]] {
        let op = Tile {
            repeats: reps.clone(),
        };
        let y = gpu_eq_cpu(&format!("Tile {reps:?}"), &op, &[&x]);
        // y[i] = x[i mod dims]
        let s = &y.shape;
        for (f, &v) in y.data.iter().enumerate() {
            let (mut rem, mut src, mut mul) = (f, 0, 1);
            let mut off = Vec::new();
            for k in (0..4).rev() {
                off.push((rem % s[k]) % x.shape[k]);
                rem /= s[k];
            }
            for (k, &c) in off.iter().enumerate() {
                src += c * mul;
                mul *= x.shape[3 - k];
            }
            assert_eq!(v, x.data[src]);
        }
    }
    let x = rng.tensor(&[2, 8, 3, 5]);
    for crd in [false, true] {
        let d2s = DepthToSpace {
            blocksize: 2,
            crd,
            to_depth: false,
        };
        let y = gpu_eq_cpu(&format!("DepthToSpace crd={crd}"), &d2s, &[&x]);
        assert_eq!(y.shape, [2, 2, 6, 10]);
        let s2d = DepthToSpace {
            to_depth: true,
            ..d2s
        };
        // SpaceToDepth inverts DepthToSpace of the same mode
        let back = gpu_eq_cpu(&format!("SpaceToDepth crd={crd}"), &s2d, &[&y]);
        assert_eq!(back.data, x.data, "SpaceToDepth(DepthToSpace(x)) crd={crd}");
    }
}

#[test]
fn trilu_gather_elements_one_hot_match_cpu_twin() {
    let mut rng = Rng::new(63);
    let x = rng.tensor(&[2, 5, 7]);
    for upper in [true, false] {
        for k in [-3, 0, 2, 9] {
            let y = gpu_eq_cpu(&format!("Trilu {upper} {k}"), &Trilu { upper, k }, &[&x]);
            let zeros = y.data.iter().filter(|&&v| v == 0.0).count();
            assert!(
                k == 9 || k == -3 || zeros > 0,
                "Trilu {upper} {k} zeroes something"
            );
        }
    }
    let x = rng.tensor(&[3, 4, 5]);
    for axis in 0..3 {
        let mut ishape = vec![2, 3, 4];
        ishape[axis] = 6;
        let n: usize = ishape.iter().product();
        let d = x.shape[axis] as i64;
        let indices: Vec<i64> = (0..n)
            .map(|_| rng.below(2 * d as usize) as i64 - d)
            .collect();
        let op = GatherElements {
            axis,
            indices,
            indices_shape: ishape,
        };
        gpu_eq_cpu(&format!("GatherElements axis {axis}"), &op, &[&x]);
    }
    let ind = Tensor::new(vec![2, 3], vec![0., 3., -1., 5., -5., 2.]).unwrap();
    let vals = Tensor::new(vec![2], vec![-2.0, 7.0]).unwrap();
    for axis in 0..3 {
        let op = OneHot { axis, depth: 4 };
        let y = gpu_eq_cpu(&format!("OneHot axis {axis}"), &op, &[&ind, &vals]);
        // 5 and -5 are out of range: 4 of the 6 indices are hot
        assert_eq!(y.data.iter().filter(|&&v| v == 7.0).count(), 4);
    }
}

#[test]
fn scatter_and_topk_match_cpu_twin() {
    let mut rng = Rng::new(64);
    let data = rng.tensor(&[4, 5, 3]);
    let reds = [
        Reduction::None,
        Reduction::Add,
        Reduction::Mul,
        Reduction::Max,
        Reduction::Min,
    ];
    // ScatterND with duplicate slices, then ScatterElements along each axis
    let idx = vec![1, 2, 3, 0, 1, 2, 0, 4];
    let upd = rng.tensor(&[4, 3]);
    for red in reds {
        let targets =
            scatter_targets(ScatterKind::Nd, &data.shape, &idx, &[4, 2], &upd.shape).unwrap();
        let op = Scatter {
            name: "ScatterND",
            reduction: red,
            targets,
        };
        gpu_eq_cpu(&format!("ScatterND {red:?}"), &op, &[&data, &upd]);
    }
    for axis in 0..3 {
        let ishape = [2, 3, 2];
        let n: usize = ishape.iter().product();
        let d = data.shape[axis];
        let idx: Vec<i64> = (0..n)
            .map(|_| rng.below(d) as i64 - (d as i64) * (rng.below(2) as i64))
            .collect();
        let upd = rng.tensor(&ishape);
        for red in reds {
            let kind = ScatterKind::Elements { axis };
            let targets = scatter_targets(kind, &data.shape, &idx, &ishape, &ishape).unwrap();
            let op = Scatter {
                name: "ScatterElements",
                reduction: red,
                targets,
            };
            gpu_eq_cpu(
                &format!("ScatterElements axis {axis} {red:?}"),
                &op,
                &[&data, &upd],
            );
        }
    }
    // TopK with ties (values rounded to a few levels), along each axis, largest and smallest
    let mut x = rng.tensor(&[3, 6, 5]);
    for v in &mut x.data {
        *v = (*v * 3.0).round();
    }
    for axis in 0..3 {
        for largest in [true, false] {
            let k = x.shape[axis] - 1;
            let values = TopK {
                axis,
                k,
                largest,
                indices: false,
            };
            let idx = TopK {
                indices: true,
                ..values
            };
            let v = gpu_eq_cpu(&format!("TopK values {axis} {largest}"), &values, &[&x]);
            let i = gpu_eq_cpu(&format!("TopK indices {axis} {largest}"), &idx, &[&x]);
            // sorted, and ties in index order
            let inner: usize = x.shape[axis + 1..].iter().product();
            for f in 0..v.data.len() {
                let r = (f / inner) % k;
                if r + 1 < k {
                    let (a, b) = (v.data[f], v.data[f + inner]);
                    assert!(if largest { a >= b } else { a <= b }, "TopK order");
                    if a == b {
                        assert!(i.data[f] < i.data[f + inner], "TopK ties");
                    }
                }
            }
        }
    }
}
