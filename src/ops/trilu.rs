//! Trilu: the upper or lower triangle (diagonal offset `k`, input 1, read on the host) of every
//! matrix in the last two dims; the rest is zero. shaders/trilu.wgsl on the GPU.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::{cpu_one, dispatch_io, expect_inputs, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, HostTensor, Tensor};

const WG: u32 = 256;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Trilu {
    pub upper: bool,
    /// Diagonal offset (positive: above the main diagonal).
    pub k: i64,
}

crate::wgsl_struct! {
    pub(crate) struct TriluParams {
        n: u32,
        rows: u32,
        cols: u32,
        k: i32,
    }
}

impl Trilu {
    fn check(&self, x: &[usize]) -> Result<()> {
        if x.len() < 2 {
            return Err(Error::invalid(
                "Trilu",
                format!("the input must have rank 2 or more, got {x:?}"),
            ));
        }
        Ok(())
    }
    /// Whether element `i` of a tensor whose last two dims are (rows, cols) is kept.
    fn keeps(&self, i: usize, rows: usize, cols: usize) -> bool {
        let d = (i % cols) as i64 - ((i / cols) % rows) as i64;
        if self.upper {
            d >= self.k
        } else {
            d <= self.k
        }
    }
    fn apply<T: Copy + Default>(&self, x: &[usize], data: &[T]) -> Vec<T> {
        let (rows, cols) = (x[x.len() - 2], x[x.len() - 1]);
        data.iter()
            .enumerate()
            .map(|(i, &v)| {
                if self.keeps(i, rows, cols) {
                    v
                } else {
                    T::default()
                }
            })
            .collect()
    }
}

impl Op for Trilu {
    crate::op_name!("Trilu");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("Trilu", inputs.len(), 1, 1)?;
        self.check(inputs[0])?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let x = &inputs[0].shape;
        self.check(x)?;
        let n = numel(x) as u32;
        if n == 0 {
            return Ok(Prepared::default());
        }
        let p = TriluParams {
            n,
            rows: x[x.len() - 2] as u32,
            cols: x[x.len() - 1] as u32,
            k: self.k.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
        };
        let pipe = ctx.pipeline(
            &shader!("trilu"),
            "main",
            &[("UPPER", self.upper as u32 as f64)],
        )?;
        dispatch_io(ctx, "Trilu", &pipe, (inputs, outputs), &p, n.div_ceil(WG))
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        cpu_one(self, inputs, |x| Ok(self.apply(&x.shape, &x.data)))
    }
}

// ---- The graph node: ONNX `Trilu` (k resolved by `infer`) ----

impl Trilu {
    pub fn from_onnx(n: &OnnxNode) -> Built<Trilu> {
        Ok(Trilu {
            upper: n.attrs.int("upper", 1) != 0,
            k: 0,
        })
    }
}

impl GraphOp for Trilu {
    crate::node_kind!("Trilu", host: 1);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        if x.shape.len() < 2 {
            return Err(cx.err(format!(
                "the input must have rank 2 or more, got {:?}",
                x.shape
            )));
        }
        if let Some(k) = cx.const_ints(1, "k")? {
            let [k] = k[..] else {
                return Err(cx.err(format!("k must hold one value, got {k:?}")));
            };
            self.k = k;
        }
        Ok(vec![(x.shape.to_vec(), x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        cx.fold_one(|x| Ok(crate::map_data!(&x.data, |v| self.apply(&x.shape, v))))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0])])
    }
}
