//! Transpose / Slice / Expand (one strided-copy op) against the CPU twin and an index-by-index
//! reference, with the shapes that take transpose4.wgsl (4 x 4 blocks: the window partition of
//! the attention blocks and its reverse) and those next to it that must not.
mod common;
use bevrt::internals::ops::layout::StridedCopy;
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
