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
//!
//! The fusion makes the strided form (`Strided`): q, k, v are any views of their buffers that
//! keep the head dim contiguous (one packed qkv projection read three times at three offsets,
//! heads split by Reshape / Transpose), the output is written in the layout of the Transpose
//! that followed the product, and an optional constant bias (relative position bias, masks) is
//! added to the scores. The token-major form is the strided one with the obvious strides, so
//! both run the same kernels.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::token_attention_gen;
use crate::ops::{dispatch_grid, expect_inputs, non_empty, shapes, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, shape_str, Tensor};

/// Output vec4s one workgroup accumulates (the shader's named registers).
const CHUNK4: usize = 8;
/// Queries per workgroup at most.
const MAX_WG: usize = 64;

#[derive(Clone, Debug, PartialEq)]
pub struct TokenAttention {
    pub heads: usize,
    /// Multiplies q k^T before the softmax (1 / sqrt(d) in the usual attention).
    pub scale: f32,
    /// None: q [n, t, C], k and v [n, tk, C], out [n, t, C] as above. Some: any strided views
    /// of the inputs (what the attention fusion traced through Reshape / Transpose / Slice).
    pub strided: Option<Box<Strided>>,
}

/// Where one operand's elements lie in its buffer: element (lead index l, token i, dim e) at
/// `off + sum_j l_j lead[j] + i tok + e` (in elements; the head dim is always contiguous).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Operand {
    pub off: usize,
    pub lead: Vec<usize>,
    pub tok: usize,
}

/// The attention of a product with leading dims `lead` (batch, heads, windows: any number,
/// at most two after merging, see `Strided::kernel_lead`): per lead index, softmax(q k^T scale
/// [+ bias]) v over `t` queries, `tk` keys, head dim `d`.
#[derive(Clone, Debug, PartialEq)]
pub struct Strided {
    pub lead: Vec<usize>,
    pub t: usize,
    pub tk: usize,
    pub d: usize,
    pub q: Operand,
    pub k: Operand,
    pub v: Operand,
    pub out: Operand,
    pub out_shape: Vec<usize>,
    /// Some(p): input 3 is an additive score bias [p, t, tk], the lead index l (flattened
    /// row-major) reading row l % p (Swin's relative position bias per head and shift mask
    /// per window, one table).
    pub bias_period: Option<usize>,
}

impl Strided {
    /// The operands in binding order: q, k, v, out.
    fn operands(&self) -> [&Operand; 4] {
        [&self.q, &self.k, &self.v, &self.out]
    }

    /// The lead dims as (size, [q, k, v, out] strides), at most two: size-1 dims dropped,
    /// neighbours merged where every operand steps through them as one dim (keeps the
    /// row-major lead index, which the bias reads). None: more than two remain.
    pub fn kernel_lead(&self) -> Option<Vec<(usize, [usize; 4])>> {
        let mut dims: Vec<(usize, [usize; 4])> = Vec::new();
        for (j, &n) in self.lead.iter().enumerate() {
            if n == 1 {
                continue;
            }
            let s = self.operands().map(|o| o.lead[j]);
            if let Some((pn, ps)) = dims.last_mut() {
                if (0..4).all(|o| ps[o] == s[o] * n) {
                    *pn *= n;
                    *ps = s;
                    continue;
                }
            }
            dims.push((n, s));
        }
        (dims.len() <= 2).then_some(dims)
    }

    /// The highest element offset operand `o` reaches, + 1.
    fn extent(&self, o: &Operand, tokens: usize) -> usize {
        let lead: usize = self
            .lead
            .iter()
            .zip(&o.lead)
            .map(|(&n, &s)| (n - 1) * s)
            .sum();
        o.off + lead + (tokens - 1) * o.tok + self.d
    }
}

crate::wgsl_struct! {
    pub(crate) struct TokenAttentionParams {
        nb: u32,
        nh: u32,
        t: u32,
        tk: u32,
        chunks: u32,
        qblocks: u32,
        groups: u32,
        scale: f32,
        bp: u32,
        _pad: [u32; 3],
        q: [u32; 4],
        k: [u32; 4],
        v: [u32; 4],
        o: [u32; 4],
    }
}

impl TokenAttention {
    /// The token-major form: q [n, t, C], k and v [n, tk, C].
    pub fn new(heads: usize, scale: f32) -> TokenAttention {
        TokenAttention {
            heads,
            scale,
            strided: None,
        }
    }

    /// The layout of valid inputs (the token-major form written as strides).
    fn layout(&self, inputs: &[&[usize]]) -> Result<Strided> {
        let op = "TokenAttention";
        if let Some(s) = &self.strided {
            let want = 3 + s.bias_period.is_some() as usize;
            expect_inputs(op, inputs.len(), want, want)?;
            let fits = [(0, &s.q, s.t), (1, &s.k, s.tk), (2, &s.v, s.tk)]
                .iter()
                .all(|&(i, o, tokens)| {
                    o.lead.len() == s.lead.len() && s.extent(o, tokens) <= numel(inputs[i])
                });
            if !fits || s.t == 0 || s.tk == 0 || s.d == 0 || s.kernel_lead().is_none() {
                return Err(Error::invalid(
                    op,
                    format!("inputs {inputs:?} do not fit {s:?}"),
                ));
            }
            if let Some(p) = s.bias_period {
                if inputs[3] != [p, s.t, s.tk] {
                    let want = format!("[{p}, {}, {}]", s.t, s.tk);
                    return Err(Error::shape(op, "bias", want, shape_str(inputs[3])));
                }
            }
            return Ok((**s).clone());
        }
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
        let d = c / self.heads;
        let rows = |tokens: usize| Operand {
            off: 0,
            lead: vec![tokens * c, d],
            tok: c,
        };
        Ok(Strided {
            lead: vec![n, self.heads],
            t,
            tk,
            d,
            q: rows(t),
            k: rows(tk),
            v: rows(tk),
            out: rows(t),
            out_shape: inputs[0].to_vec(),
            bias_period: None,
        })
    }
}

impl Op for TokenAttention {
    crate::op_name!("TokenAttention");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        Ok(vec![self.layout(inputs)?.out_shape])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let s = self.layout(&shapes(inputs))?;
        if outputs[0].shape != s.out_shape {
            return Err(Error::shape(
                "TokenAttention",
                "output",
                shape_str(&s.out_shape),
                shape_str(&outputs[0].shape),
            ));
        }
        let big = [inputs[0], inputs[1], inputs[2], outputs[0]]
            .iter()
            .any(|x| numel(&x.shape) > u32::MAX as usize);
        if big {
            return Err(Error::invalid(
                "TokenAttention",
                "an operand over 2^32 elements",
            ));
        }
        let mut lead = s.kernel_lead().unwrap_or_default();
        while lead.len() < 2 {
            lead.insert(0, (1, [0; 4]));
        }
        let (t, d) = (s.t, s.d);
        let n4 = d.div_ceil(4);
        let ch = n4.min(CHUNK4);
        let chunks = n4.div_ceil(ch);
        // 8-lane subgroups of 8 queries sharing key / value loads (lavapipe), else whole vec4
        // head slices: the vec4 variant (a quarter of the load instructions), else scalar.
        let strides =
            |o: usize, x: &Operand| [x.off, lead[0].1[o], lead[1].1[o], x.tok].map(|v| v as u32);
        let [q, k, v, o] = [0, 1, 2, 3].map(|i| strides(i, s.operands()[i]));
        let vec4 = d % 4 == 0 && [q, k, v, o].iter().flatten().all(|x| x % 4 == 0);
        let sg = vec4 && ctx.has_subgroups_of_8() && d <= 4 * token_attention_gen::MAX_N4;
        // The subgroup kernel's workgroups are whole subgroups: a window of 49 tokens (Swin)
        // takes 56 lanes, the 7 past T computing a clamped query and storing nothing.
        let wg = if sg {
            t.min(MAX_WG).next_multiple_of(8)
        } else {
            t.min(MAX_WG)
        };
        let qblocks = t.div_ceil(wg);
        let groups = lead[0].0 * lead[1].0 * chunks * qblocks;
        let pipeline = if sg {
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
            nb: lead[0].0 as u32,
            nh: lead[1].0 as u32,
            t: t as u32,
            tk: s.tk as u32,
            chunks: chunks as u32,
            qblocks: qblocks as u32,
            groups: groups as u32,
            scale: self.scale,
            bp: s.bias_period.unwrap_or(0) as u32,
            _pad: [0; 3],
            q,
            k,
            v,
            o,
        };
        // Without a bias the shader never reads binding 4; q stands in for it.
        let bias = inputs.get(3).copied().unwrap_or(inputs[0]);
        dispatch_grid(
            ctx,
            "TokenAttention",
            &pipeline,
            &[inputs[0], inputs[1], inputs[2], outputs[0], bias],
            &params,
            groups as u32,
        )
        .map(Prepared::one)
    }
    /// The reference: scores materialized, softmax with the max subtracted, then the weighted
    /// sum (in f64).
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let s = self.layout(&shapes(inputs))?;
        let (t, tk, d) = (s.t, s.tk, s.d);
        let (q, k, v) = (&inputs[0].data, &inputs[1].data, &inputs[2].data);
        let mut out = vec![0f32; numel(&s.out_shape)];
        let mut sc = vec![0f64; tk];
        let nl: usize = s.lead.iter().product();
        for l in 0..nl {
            // the lead index's offset in each operand (row-major decode)
            let mut base = [s.q.off, s.k.off, s.v.off, s.out.off];
            let mut rest = l;
            for j in (0..s.lead.len()).rev() {
                let idx = rest % s.lead[j];
                rest /= s.lead[j];
                for (b, o) in base.iter_mut().zip(s.operands()) {
                    *b += idx * o.lead[j];
                }
            }
            for i in 0..t {
                let qi = base[0] + i * s.q.tok;
                for (j, sj) in sc.iter_mut().enumerate() {
                    let kj = base[1] + j * s.k.tok;
                    let dot: f64 = (0..d).map(|e| q[qi + e] as f64 * k[kj + e] as f64).sum();
                    *sj = dot * self.scale as f64;
                    if let Some(p) = s.bias_period {
                        *sj += inputs[3].data[((l % p) * t + i) * tk + j] as f64;
                    }
                }
                let mx = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let den: f64 = sc.iter().map(|x| (x - mx).exp()).sum();
                for e in 0..d {
                    let mut acc = 0f64;
                    for (j, sj) in sc.iter().enumerate() {
                        acc += (sj - mx).exp() * v[base[2] + j * s.v.tok + e] as f64;
                    }
                    out[base[3] + i * s.out.tok + e] = (acc / den) as f32;
                }
            }
        }
        Ok(vec![Tensor {
            shape: s.out_shape.clone(),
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
        let shape = match &self.strided {
            Some(s) => s.out_shape.clone(),
            None => cx.shape(0)?.to_vec(),
        };
        Ok(vec![(shape, DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let n = 3 + self
            .strided
            .as_ref()
            .is_some_and(|s| s.bias_period.is_some()) as usize;
        for i in 0..n {
            cx.input(i)?;
        }
        Ok(vec![Kernel::new(self.clone(), 0..n)])
    }
}
