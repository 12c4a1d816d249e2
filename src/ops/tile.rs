//! Tile: the input repeated `repeats[k]` times along each axis k (`repeats` is input 1, read on
//! the host). One strided read (`layout::strided_read`): every repeated axis k becomes the pair
//! (repeats[k], stride 0), (dim k, its stride), so output element (.., r_k, i_k, ..) reads input
//! element (.., i_k, ..).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::layout::{strided_read, strides, Strided, MAX_RANK};
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::{cpu_one, one_output, Op, Prepared, Tensors};
use crate::tensor::{HostTensor, Tensor};

#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Tile {
    /// One count per input axis (from input 1; resolved by `infer`).
    pub repeats: Vec<usize>,
}

impl Tile {
    pub fn out_shape(&self, x: &[usize]) -> std::result::Result<Vec<usize>, String> {
        if self.repeats.len() != x.len() {
            return Err(format!(
                "repeats {:?} must have one count per axis of the rank-{} input {x:?}",
                self.repeats,
                x.len()
            ));
        }
        Ok(x.iter().zip(&self.repeats).map(|(d, r)| d * r).collect())
    }

    /// The strided gather: axes of size 1 and repeat counts of 1 are left out (zero ones kept:
    /// the read is then empty), so a rank-r
    /// input with m repeated axes reads through at most r + m dims.
    pub fn plan(&self, x: &[usize]) -> Result<Strided> {
        self.out_shape(x).map_err(|m| Error::invalid("Tile", m))?;
        let st = strides(x);
        let (mut shape, mut strd) = (Vec::new(), Vec::new());
        for k in 0..x.len() {
            if self.repeats[k] != 1 {
                shape.push(self.repeats[k]);
                strd.push(0);
            }
            if x[k] != 1 {
                shape.push(x[k]);
                strd.push(st[k]);
            }
        }
        if shape.len() > MAX_RANK {
            return Err(Error::invalid(
                "Tile",
                format!(
                    "{x:?} repeated {:?} needs a {}-D read; the copy kernel takes {MAX_RANK}",
                    self.repeats,
                    shape.len()
                ),
            ));
        }
        Ok(Strided {
            shape,
            base: 0,
            strides: strd,
        })
    }
}

impl Op for Tile {
    crate::op_name!("Tile");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        one_output("Tile", inputs, |x| self.out_shape(x))
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let plan = self.plan(&inputs[0].shape)?;
        strided_read(ctx, "Tile", inputs[0], outputs[0], &plan)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        cpu_one(self, inputs, |x| Ok(self.plan(&x.shape)?.apply(&x.data)))
    }
}

// ---- The graph node: ONNX `Tile` is this op ----

impl Tile {
    pub fn from_onnx(_n: &OnnxNode) -> Built<Tile> {
        Ok(Tile::default())
    }
}

impl GraphOp for Tile {
    crate::node_kind!("Tile", host: 1);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let reps = cx.required_ints(1, "repeats")?;
        if let Some(r) = reps.iter().find(|&&r| r < 0) {
            return Err(cx.err(format!("repeats {reps:?}: a negative count {r}")));
        }
        self.repeats = reps.iter().map(|&r| r as usize).collect();
        let out = self.out_shape(x.shape).map_err(|m| cx.err(m))?;
        Ok(vec![(out, x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        cx.fold_one(|x| Ok(self.plan(&x.shape)?.apply_data(&x.data)))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(self.clone(), [0])])
    }
}
