//! ONNX `Where`: out = condition ? x : y elementwise, numpy broadcasting of all three inputs.
//! The condition is a bool (int64 in the graph, 0.0 / 1.0 on the GPU, nonzero is true); x and y
//! are float32, or int64 / bool values held exactly as f32 (bools from comparisons, small
//! integer constants). Constant inputs fold on the CPU (int64 exactly).

use crate::error::Result;
use crate::gpu::Context;
use crate::ops::elementwise::{broadcast_offsets, broadcast_shape, broadcast_strides};
use crate::ops::node::{GraphOp, Kernel, NodeCx, Outputs};
use crate::ops::{dispatch_grid, expect_inputs, non_empty, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, DType, Data, HostTensor, Tensor};

const WG: u32 = 256;
use crate::ops::layout::{check_rank, ranked, MAX_RANK};
/// The largest magnitude up to which every integer is exact in f32.
const F32_EXACT: i64 = 1 << 24;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Where;

crate::wgsl_struct! {
    pub(crate) struct WhereParams {
        n: u32, rank: u32, _pad: [u32; 2],
        shape: [u32; MAX_RANK], c_strides: [u32; MAX_RANK],
        x_strides: [u32; MAX_RANK], y_strides: [u32; MAX_RANK],
    }
}

impl Where {
    fn out_shape(inputs: &[&[usize]]) -> Result<Vec<usize>> {
        let s = broadcast_shape("Where", inputs[0], inputs[1])?;
        broadcast_shape("Where", &s, inputs[2])
    }
}

impl Op for Where {
    crate::op_name!("Where");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("Where", inputs.len(), 3, 3)?;
        for (s, name) in inputs.iter().zip(["condition", "x", "y"]) {
            non_empty("Where", name, s)?;
        }
        let out = Self::out_shape(inputs)?;
        check_rank("Where", "condition", &out)?;
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let out = &outputs[0].shape;
        let st: Vec<Vec<usize>> = inputs
            .iter()
            .map(|t| broadcast_strides(&t.shape, out))
            .collect();
        let st = |k: usize| ranked(st[k].iter().map(|&s| s as u32), 0);
        let p = WhereParams {
            n: numel(out) as u32,
            rank: out.len().max(1) as u32,
            _pad: [0; 2],
            shape: ranked(out.iter().map(|&d| d as u32), 1),
            c_strides: st(0),
            x_strides: st(1),
            y_strides: st(2),
        };
        let pipe = ctx.pipeline(&shader!("where"), "main", &[])?;
        dispatch_grid(
            ctx,
            "Where",
            &pipe,
            &[inputs[0], inputs[1], inputs[2], outputs[0]],
            &p,
            p.n.div_ceil(WG),
        )
        .map(Prepared::one)
    }
    crate::divides_elementwise!();
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape.as_slice()).collect();
        let out = Self::out_shape(&shapes)?;
        let idx = broadcast_offsets(&out, &shapes);
        let (c, x, y) = (&inputs[0].data, &inputs[1].data, &inputs[2].data);
        let data = (0..numel(&out))
            .map(|k| {
                if c[idx[0][k]] != 0.0 {
                    x[idx[1][k]]
                } else {
                    y[idx[2][k]]
                }
            })
            .collect();
        Ok(vec![Tensor { shape: out, data }])
    }
}

impl GraphOp for Where {
    crate::node_kind!("Where");
    fn exact_ints(&self) -> bool {
        true
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let (c, x, y) = (cx.input(0)?, cx.input(1)?, cx.input(2)?);
        if c.dtype != DType::I64 {
            return Err(cx.err(format!(
                "condition `{}` is {}; Where takes a bool condition",
                c.name,
                c.dtype.name()
            )));
        }
        if x.dtype != y.dtype {
            return Err(cx.err(format!(
                "x is {} and y is {}; Where takes one type for both",
                x.dtype.name(),
                y.dtype.name()
            )));
        }
        let s = cx.broadcast(c.shape, x.shape)?;
        Ok(vec![(cx.broadcast(&s, y.shape)?, x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let (Some(c), Some(x), Some(y)) = (cx.konst(0), cx.konst(1), cx.konst(2)) else {
            return Ok(None);
        };
        let out = cx.out_shape(0);
        let idx = broadcast_offsets(out, &[&c.shape, &x.shape, &y.shape]);
        let c = c.as_i64();
        let pick = |k: usize| c[idx[0][k]] != 0;
        let n = numel(out);
        let data = match cx.out_dtype(0) {
            DType::I64 => {
                let (a, b) = (x.as_i64(), y.as_i64());
                Data::I64(
                    (0..n)
                        .map(|k| if pick(k) { a[idx[1][k]] } else { b[idx[2][k]] })
                        .collect(),
                )
            }
            _ => {
                let (a, b) = (x.as_f32(), y.as_f32());
                Data::F32(
                    (0..n)
                        .map(|k| if pick(k) { a[idx[1][k]] } else { b[idx[2][k]] })
                        .collect(),
                )
            }
        };
        Ok(Some(vec![HostTensor {
            shape: out.to_vec(),
            data,
        }]))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        // Integer constants are uploaded as f32: exact only up to 2^24.
        for i in 1..3 {
            if let Some(t) = cx.konst(i) {
                if let Data::I64(v) = &t.data {
                    if let Some(bad) = v.iter().find(|v| v.abs() > F32_EXACT) {
                        return Err(cx.err(format!(
                            "int64 input {i} holds {bad}: integers computed on the GPU are exact f32 values, |v| <= 2^24"
                        )));
                    }
                }
            }
        }
        Ok(vec![Kernel::new(*self, [0, 1, 2])])
    }
}
