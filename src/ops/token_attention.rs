//! Multi-head attention over token rows: the core of the windowed-attention subgraph that torch
//! exports (Reshape -> Transpose -> MatMul -> Mul -> Softmax -> MatMul -> Transpose -> Reshape),
//! fused by `graph::passes::fuse` into one barrier-free dispatch (`shaders/token_attention.wgsl`:
//! one invocation per (row block, head, query), online softmax over the keys, no score matrix
//! in memory; `token_attention_v4.wgsl`, the same with vec4 loads, when head slices are whole
//! vec4s).
//!
//! Inputs q [n, t, C], k and v [n, tk, C] (C = heads * d; head `h` owns channels h d ..
//! (h + 1) d; tk differs from t where keys come from a reduced sequence, as in SegFormer's
//! efficient self-attention). Output [n, t, C]: per row block and head, softmax((q k^T) * scale) v.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::token_attention_gen;
use crate::ops::{
    dispatch_grid, expect_inputs, fits_u32, non_empty, shapes, Op, Prepared, Tensors,
};
use crate::shader;
use crate::tensor::{shape_str, Tensor};

/// Output vec4s one workgroup accumulates (the shader's named registers).
const CHUNK4: usize = 8;
/// Queries per workgroup at most.
const MAX_WG: usize = 64;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TokenAttention {
    pub heads: usize,
    /// Multiplies q k^T before the softmax (1 / sqrt(d) in the usual attention).
    pub scale: f32,
}

crate::wgsl_struct! {
    pub(crate) struct TokenAttentionParams {
        n: u32,
        t: u32,
        c: u32,
        heads: u32,
        chunks: u32,
        qblocks: u32,
        groups: u32,
        scale: f32,
        tk: u32,
        _pad: [u32; 3],
    }
}

impl TokenAttention {
    /// (n, t, tk, c, d) of valid inputs.
    fn dims(&self, inputs: &[&[usize]]) -> Result<(usize, usize, usize, usize, usize)> {
        let op = "TokenAttention";
        expect_inputs(op, inputs.len(), 3, 3)?;
        let [n, t, c] = match inputs[0] {
            [n, t, c] => [*n, *t, *c],
            s => return Err(Error::shape(op, "q", "[n, t, C]", shape_str(s))),
        };
        non_empty(op, "q", inputs[0])?;
        let tk = match inputs[1] {
            [kn, tk, kc] if *kn == n && *kc == c && *tk > 0 => *tk,
            s => {
                return Err(Error::shape(
                    op,
                    "k",
                    format!("[{n}, tk >= 1, {c}]"),
                    shape_str(s),
                ))
            }
        };
        if inputs[2] != inputs[1] {
            return Err(Error::shape(
                op,
                "v",
                shape_str(inputs[1]),
                shape_str(inputs[2]),
            ));
        }
        if self.heads == 0 || c % self.heads != 0 {
            return Err(Error::invalid(
                op,
                format!("{} heads do not divide the {c} channels of `q`", self.heads),
            ));
        }
        fits_u32(op, "q", inputs[0])?;
        Ok((n, t, tk, c, c / self.heads))
    }
}

impl Op for TokenAttention {
    crate::op_name!("TokenAttention");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        self.dims(inputs)?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let (n, t, tk, c, d) = self.dims(&shapes(inputs))?;
        if outputs[0].shape != inputs[0].shape {
            return Err(Error::shape(
                "TokenAttention",
                "output",
                shape_str(&inputs[0].shape),
                shape_str(&outputs[0].shape),
            ));
        }
        let n4 = d.div_ceil(4);
        let ch = n4.min(CHUNK4);
        let chunks = n4.div_ceil(ch);
        let wg = t.min(MAX_WG);
        let qblocks = t.div_ceil(wg);
        let groups = n * self.heads * chunks * qblocks;
        // 8-lane subgroups of 8 queries sharing key / value loads (lavapipe), else whole vec4
        // head slices: the vec4 variant (a quarter of the load instructions), else scalar.
        let vec4 = d % 4 == 0 && c % 4 == 0;
        let pipeline = if vec4
            && ctx.has_subgroups_of_8()
            && d <= 4 * token_attention_gen::MAX_N4
            && t % 8 == 0
        {
            ctx.pipeline(
                &crate::ops::token_attention_sg(),
                "main",
                &[("N4", n4 as f64), ("WG", wg as f64)],
            )?
        } else {
            let shader = if vec4 {
                shader!("token_attention_v4")
            } else {
                shader!("token_attention")
            };
            ctx.pipeline(
                &shader,
                "main",
                &[
                    ("D", d as f64),
                    ("N4", n4 as f64),
                    ("QN", n4.min(8) as f64),
                    ("CH", ch as f64),
                    ("WG", wg as f64),
                ],
            )?
        };
        let params = TokenAttentionParams {
            n: n as u32,
            t: t as u32,
            c: c as u32,
            heads: self.heads as u32,
            chunks: chunks as u32,
            qblocks: qblocks as u32,
            groups: groups as u32,
            scale: self.scale,
            tk: tk as u32,
            _pad: [0; 3],
        };
        dispatch_grid(
            ctx,
            "TokenAttention",
            &pipeline,
            &[inputs[0], inputs[1], inputs[2], outputs[0]],
            &params,
            groups as u32,
        )
        .map(Prepared::one)
    }
    /// The reference: scores materialized, softmax with the max subtracted, then the weighted
    /// sum (in f64).
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (n, t, tk, c, d) = self.dims(&shapes(inputs))?;
        let (q, k, v) = (&inputs[0].data, &inputs[1].data, &inputs[2].data);
        let mut out = vec![0f32; n * t * c];
        let mut s = vec![0f64; tk];
        for b in 0..n {
            for h in 0..self.heads {
                for i in 0..t {
                    let qi = (b * t + i) * c + h * d;
                    for (j, sj) in s.iter_mut().enumerate() {
                        let kj = (b * tk + j) * c + h * d;
                        let dot: f64 = (0..d).map(|e| q[qi + e] as f64 * k[kj + e] as f64).sum();
                        *sj = dot * self.scale as f64;
                    }
                    let mx = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    let den: f64 = s.iter().map(|x| (x - mx).exp()).sum();
                    for e in 0..d {
                        let mut acc = 0f64;
                        for (j, sj) in s.iter().enumerate() {
                            acc += (sj - mx).exp() * v[(b * tk + j) * c + h * d + e] as f64;
                        }
                        out[qi + e] = (acc / den) as f32;
                    }
                }
            }
        }
        Ok(vec![Tensor {
            shape: inputs[0].shape.clone(),
            data: out,
        }])
    }
}

// ---- The graph node: made by the attention fusion (passes::fuse), inputs q, k, v ----

use crate::ops::node::{GraphOp, Kernel, NodeCx, Outputs};
use crate::tensor::DType;

impl GraphOp for TokenAttention {
    crate::node_kind!("TokenAttention");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        Ok(vec![(cx.shape(0)?.to_vec(), DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        for i in 0..3 {
            cx.input(i)?;
        }
        Ok(vec![Kernel::new(*self, 0..3)])
    }
}
