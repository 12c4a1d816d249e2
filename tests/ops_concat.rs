//! Concat on the GPU against its CPU twin and an index-level reference.
mod common;
use bevrt::internals::ops::concat::Concat;
use bevrt::internals::ops::{run, Op};
use bevrt::tensor::{GpuTensor, Tensor};
use common::*;

#[test]
fn concat_matches_cpu_twin_on_every_axis() {
    let ctx = ctx();
    let mut rng = Rng::new(31);
    for base in [
        vec![1usize],
        vec![7, 13],
        vec![2, 3, 5, 9],
        vec![1, 1, 1, 1],
        vec![2, 4, 3, 1, 2],
        // whole runs of 16 words per chunk (concat_run.wgsl) on the inner axes
        vec![2, 3, 4, 8],
        vec![3, 2, 16, 12],
    ] {
        let r = base.len() as i64;
        for axis in -r..r {
            let a = axis.rem_euclid(r) as usize;
            let parts: Vec<Tensor> = (0..3)
                .map(|i| {
                    let mut s = base.clone();
                    s[a] = 1 + (i * 2 + a) % 4;
                    rng.tensor(&s)
                })
                .collect();
            let g: Vec<GpuTensor> = parts.iter().map(|t| ctx.upload(t).unwrap()).collect();
            let op = Concat { axis };
            let got = ctx
                .download(&run(&ctx, &op, &g.iter().collect::<Vec<_>>()).unwrap()[0])
                .unwrap();
            let want = &op.cpu(&parts.iter().collect::<Vec<_>>()).unwrap()[0];
            assert_eq!(got.shape, want.shape);
            assert_eq!(got.data, want.data, "Concat axis {axis} of {base:?}");
            // reference by index: output element at axis index k comes from the part covering k
            let out = &want.shape;
            let inner: usize = out[a + 1..].iter().product();
            for (i, v) in want.data.iter().enumerate() {
                let (o, k, j) = (i / (out[a] * inner), (i / inner) % out[a], i % inner);
                let (mut k2, mut p) = (k, 0);
                while k2 >= parts[p].shape[a] {
                    k2 -= parts[p].shape[a];
                    p += 1;
                }
                assert_eq!(*v, parts[p].data[(o * parts[p].shape[a] + k2) * inner + j]);
            }
        }
    }
}

#[test]
fn concat_of_many_inputs_beyond_the_binding_limit() {
    let ctx = ctx();
    let n = ctx.limits.max_storage_buffers_per_shader_stage as usize + 5;
    let mut rng = Rng::new(32);
    let parts: Vec<Tensor> = (0..n).map(|i| rng.tensor(&[2, 1 + i % 3, 3, 5])).collect();
    let g: Vec<GpuTensor> = parts.iter().map(|t| ctx.upload(t).unwrap()).collect();
    let op = Concat { axis: 1 };
    let got = ctx
        .download(&run(&ctx, &op, &g.iter().collect::<Vec<_>>()).unwrap()[0])
        .unwrap();
    let want = &op.cpu(&parts.iter().collect::<Vec<_>>()).unwrap()[0];
    assert_eq!(got.data, want.data);
    let again = ctx
        .download(&run(&ctx, &op, &g.iter().collect::<Vec<_>>()).unwrap()[0])
        .unwrap();
    assert_eq!(got.data, again.data, "bit-identical runs");
}

#[test]
fn concat_skips_empty_inputs_and_copies_u32() {
    let ctx = ctx();
    let a = ctx.upload_u32(&[1, 2, 2], &[1, 2, 3, 4]).unwrap();
    let empty = ctx.upload_u32(&[1, 0, 2], &[]).unwrap();
    let b = ctx.upload_u32(&[1, 1, 2], &[u32::MAX, 7]).unwrap();
    let op = Concat { axis: 1 };
    let out = ctx.empty(&[1, 3, 2], bevrt::tensor::DType::U32).unwrap();
    let p = op.prepare(&ctx, &[&a, &empty, &b], &[&out]).unwrap();
    ctx.run(&p.dispatches).unwrap();
    assert_eq!(
        ctx.download_u32(&out).unwrap(),
        vec![1, 2, 3, 4, u32::MAX, 7]
    );
}

#[test]
fn bad_shapes_are_errors_naming_the_input() {
    let op = Concat { axis: 1 };
    let e = op
        .output_shapes(&[&[2, 3, 4], &[2, 3, 5]])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Concat")
            && e.contains("input 1")
            && e.contains("[2, *, 4]")
            && e.contains("[2, 3, 5]"),
        "{e}"
    );
    let e = op
        .output_shapes(&[&[2, 3, 4], &[2, 3]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("input 1"), "{e}");
    let e = op.output_shapes(&[]).unwrap_err().to_string();
    assert!(e.contains("at least one input"), "{e}");
    let e = Concat { axis: 3 }
        .output_shapes(&[&[2, 3, 4]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("axis 3"), "{e}");
}
