//! Transpose / Slice / Expand (one strided-copy op) against the CPU twin and an index-by-index
//! reference, with the shapes that take transpose4.wgsl (4 x 4 blocks: the window partition of
//! the attention blocks and its reverse) and those next to it that must not.
mod common;
use bevrt::internals::ops::layout::{Gather, StridedCopy};
use bevrt::internals::ops::{run, Op};
use common::*;

#[test]
fn transposes_match_cpu_twin_and_index_reference() {
    let ctx = ctx();
    let mut rng = Rng::new(51);
    let cases: [(&[usize], &[usize]); 7] = [
        // window partition [N, C, h/4, 4, w/4, 4] -> [N, h/4, w/4, 4, 4, C] and its reverse
        (&[2, 16, 2, 4, 3, 4], &[0, 2, 4, 3, 5, 1]),
        (&[2, 2, 3, 4, 4, 16], &[0, 5, 1, 3, 2, 4]),
        // plain 2-D and 3-D transposes of whole vec4s
        (&[8, 12], &[1, 0]),
        (&[3, 4, 8], &[0, 2, 1]),
        // not whole vec4s on one side: the scalar kernel
        (&[6, 12], &[1, 0]),
        (&[3, 5, 8], &[0, 2, 1]),
        (&[2, 3, 4, 5], &[3, 2, 0, 1]),
    ];
    for (shape, perm) in cases {
        let x = rng.tensor(shape);
        let op = StridedCopy::Transpose {
            perm: perm.to_vec(),
        };
        let want = op.cpu(&[&x]).unwrap().remove(0);
        let g = ctx.upload(&x).unwrap();
        let got = ctx.download(&run(&ctx, &op, &[&g]).unwrap()[0]).unwrap();
        assert_eq!(got.shape, want.shape);
        assert_eq!(got.data, want.data, "Transpose {shape:?} perm {perm:?}");
        // out[i_0, .., i_r] = x[j] with j_perm[k] = i_k
        let out = &want.shape;
        let r = shape.len();
        for (flat, v) in got.data.iter().enumerate() {
            let mut rem = flat;
            let mut idx = vec![0; r];
            for k in (0..r).rev() {
                idx[k] = rem % out[k];
                rem /= out[k];
            }
            let mut src = vec![0; r];
            for k in 0..r {
                src[perm[k]] = idx[k];
            }
            let j = src.iter().zip(shape).fold(0, |acc, (&i, &d)| acc * d + i);
            assert_eq!(*v, x.data[j]);
        }
    }
}

#[test]
fn slices_expands_and_gathers_match_cpu_twin() {
    // whole aligned vec4s along the last axis take the vec4 copy entries (strided_copy.wgsl
    // main_v4, block_copy.wgsl main_v4, gather.wgsl main_v4); the others the scalar ones
    let ctx = ctx();
    let mut rng = Rng::new(52);
    let slice = |starts: &[i64], steps: &[i64], out: &[usize]| StridedCopy::Slice {
        starts: starts.to_vec(),
        steps: steps.to_vec(),
        out: out.to_vec(),
    };
    let cases: Vec<(&[usize], Box<dyn Op>)> = vec![
        // last axis, runs of 2 and 1 vec4s
        (
            &[2, 3, 5, 16],
            Box::new(slice(&[0, 0, 0, 4], &[1; 4], &[2, 3, 5, 8])),
        ),
        (
            &[2, 3, 5, 16],
            Box::new(slice(&[0, 0, 0, 4], &[1; 4], &[2, 3, 5, 12])),
        ),
        // channels: contiguous blocks (block copy), of whole vec4s and not
        (
            &[2, 8, 3, 4],
            Box::new(slice(&[0, 4, 0, 0], &[1; 4], &[2, 4, 3, 4])),
        ),
        (
            &[2, 8, 3, 3],
            Box::new(slice(&[0, 4, 0, 0], &[1; 4], &[2, 4, 3, 3])),
        ),
        // a stepped middle axis over vec4 rows; unaligned, negative steps
        (
            &[2, 6, 3, 8],
            Box::new(slice(&[0, 1, 0, 0], &[1, 2, 1, 1], &[2, 3, 3, 8])),
        ),
        (
            &[2, 3, 5, 7],
            Box::new(slice(&[0, 0, 0, 1], &[1; 4], &[2, 3, 5, 5])),
        ),
        (
            &[2, 3, 5, 8],
            Box::new(slice(&[0, 0, 0, 7], &[1, 1, 1, -1], &[2, 3, 5, 8])),
        ),
        (
            &[2, 3, 5, 8],
            Box::new(slice(&[0, 0, 0, 1], &[1; 4], &[2, 3, 5, 4])),
        ),
        // broadcasts of whole vec4 rows and of columns
        (
            &[1, 3, 1, 8],
            Box::new(StridedCopy::Expand {
                out: vec![2, 3, 4, 8],
            }),
        ),
        (
            &[3, 1],
            Box::new(StridedCopy::Expand { out: vec![2, 3, 8] }),
        ),
    ];
    // (data shape, axis, indices, indices shape)
    type GatherCase<'a> = (&'a [usize], usize, &'a [i64], &'a [usize]);
    let gathers: [GatherCase; 4] = [
        (&[10, 8], 0, &[3, 0, 9, 3, -1], &[5]),
        (&[2, 5, 12], 1, &[4, 1], &[2]),
        (&[2, 5, 7], 1, &[4, 1, 1], &[3]),
        (&[2, 3, 4, 8], 2, &[2], &[]),
    ];
    let mut all = cases;
    for (shape, axis, idx, idx_shape) in gathers {
        all.push((
            shape,
            Box::new(Gather {
                axis,
                indices: idx.to_vec(),
                indices_shape: idx_shape.to_vec(),
            }),
        ));
    }
    for (shape, op) in all {
        let x = rng.tensor(shape);
        let want = op.cpu(&[&x]).unwrap().remove(0);
        let g = ctx.upload(&x).unwrap();
        let got = ctx
            .download(&run(&ctx, op.as_ref(), &[&g]).unwrap()[0])
            .unwrap();
        assert_eq!(got.shape, want.shape, "{} {shape:?}", op.name());
        assert_eq!(got.data, want.data, "{} {shape:?}", op.name());
    }
}
