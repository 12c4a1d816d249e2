//! DepthToSpace (DCR and CRD modes) and SpaceToDepth (DCR, and CRD from opset 28): each is one
//! strided read of the input viewed as 6-D (`layout::strided_read`: the strided-copy kernel, or
//! its transposed-vec4 variant where it applies); the CPU twin and constant folding run the same
//! `Strided` plan.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::layout::{strided_read, Strided};
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::{expect_inputs, Op, Prepared, Tensors};
use crate::tensor::{HostTensor, Tensor};

/// `DepthToSpace` ([N, C, H, W] -> [N, C / b^2, H b, W b]) or, with `to_depth`, `SpaceToDepth`
/// ([N, C, H, W] -> [N, C b^2, H / b, W / b]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DepthToSpace {
    pub blocksize: usize,
    /// Mode CRD (column, row, depth: the channel index is the slowest); else DCR (the default).
    pub crd: bool,
    /// SpaceToDepth instead.
    pub to_depth: bool,
}

impl DepthToSpace {
    fn op_name(&self) -> &'static str {
        if self.to_depth {
            "SpaceToDepth"
        } else {
            "DepthToSpace"
        }
    }

    /// The output shape, or an error naming what does not divide.
    pub fn out_shape(&self, x: &[usize]) -> std::result::Result<Vec<usize>, String> {
        let b = self.blocksize;
        if x.len() != 4 {
            return Err(format!("the input must be 4-D [N, C, H, W], got {x:?}"));
        }
        if b == 0 {
            return Err("blocksize must be positive".into());
        }
        let [n, c, h, w] = [x[0], x[1], x[2], x[3]];
        if self.to_depth {
            if h % b != 0 || w % b != 0 {
                return Err(format!(
                    "H and W of {x:?} must be multiples of blocksize {b}"
                ));
            }
            Ok(vec![n, c * b * b, h / b, w / b])
        } else {
            if c % (b * b) != 0 {
                return Err(format!(
                    "C of {x:?} must be a multiple of blocksize^2 = {}",
                    b * b
                ));
            }
            Ok(vec![n, c / (b * b), h * b, w * b])
        }
    }

    /// The read of the input (its strides) in output order, as a 6-D strided gather.
    pub fn plan(&self, x: &[usize]) -> Result<Strided> {
        self.out_shape(x)
            .map_err(|m| Error::invalid(self.op_name(), m))?;
        let b = self.blocksize;
        let [n, c, h, w] = [x[0], x[1], x[2], x[3]];
        let (sn, hw) = ((c * h * w) as i64, (h * w) as i64);
        let bi = b as i64;
        let (shape, strides) = if self.to_depth {
            // [N, C, H/b, b1, W/b, b2]; strides of the input view
            let (s_c, s_h, s_b1, s_w, s_b2) = (hw, bi * w as i64, w as i64, bi, 1);
            let (h2, w2) = (h / b, w / b);
            if self.crd {
                (
                    vec![n, c, b, b, h2, w2],
                    vec![sn, s_c, s_b1, s_b2, s_h, s_w],
                )
            } else {
                (
                    vec![n, b, b, c, h2, w2],
                    vec![sn, s_b1, s_b2, s_c, s_h, s_w],
                )
            }
        } else {
            let c2 = c / (b * b);
            // channel = (b1 * b + b2) * C' + c' (DCR) or (c' * b + b1) * b + b2 (CRD)
            let (s_b1, s_b2, s_c) = if self.crd {
                (bi * hw, hw, bi * bi * hw)
            } else {
                (bi * c2 as i64 * hw, c2 as i64 * hw, hw)
            };
            (
                vec![n, c2, h, b, w, b],
                vec![sn, s_c, w as i64, s_b1, 1, s_b2],
            )
        };
        Ok(Strided {
            shape,
            base: 0,
            strides,
        })
    }
}

impl Op for DepthToSpace {
    fn name(&self) -> &str {
        self.op_name()
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs(self.op_name(), inputs.len(), 1, 1)?;
        let out = self
            .out_shape(inputs[0])
            .map_err(|m| Error::invalid(self.op_name(), m))?;
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let plan = self.plan(&inputs[0].shape)?;
        strided_read(ctx, self.op_name(), inputs[0], outputs[0], &plan)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let out = self.output_shapes(&[&x.shape])?.remove(0);
        Ok(vec![Tensor {
            data: self.plan(&x.shape)?.apply(&x.data),
            shape: out,
        }])
    }
}

// ---- The graph node: ONNX `DepthToSpace` / `SpaceToDepth` are this op ----

impl DepthToSpace {
    pub fn from_onnx(n: &OnnxNode) -> Built<DepthToSpace> {
        let to_depth = n.op_type == "SpaceToDepth";
        let b = n.attrs.int("blocksize", 0);
        if b <= 0 {
            return Err(format!("blocksize {b}: a positive blocksize is required"));
        }
        let mode = n.attrs.string("mode").unwrap_or_else(|| "DCR".into());
        let crd = match mode.as_str() {
            "DCR" => false,
            "CRD" => true,
            m => return Err(format!("mode `{m}` (DCR or CRD)")),
        };
        Ok(DepthToSpace {
            blocksize: b as usize,
            crd,
            to_depth,
        })
    }
}

impl GraphOp for DepthToSpace {
    fn kind(&self) -> &'static str {
        self.op_name()
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let out = self.out_shape(x.shape).map_err(|m| cx.err(m))?;
        Ok(vec![(out, x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        cx.fold_one(|x| Ok(self.plan(&x.shape)?.apply_data(&x.data)))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0])])
    }
}
