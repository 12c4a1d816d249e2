//! Concat of same-rank tensors along any axis (channels is the main case). One contiguous
//! block-copy dispatch per input, each binding just that input and the output, so any number of
//! inputs works regardless of the adapter's storage-binding limit. Inputs with a zero-sized
//! axis contribute nothing (ONNX allows them). Words are copied bit-exactly (f32/u32/i32).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::softmax::normalize_axis;
use crate::ops::{dispatch_grid, fits_u32, non_empty, shapes, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, shape_str, DType, Tensor};

const WG: u32 = 256;
/// concat_run.wgsl's workgroup size (each invocation copies 16 words).
const RUN_WG: u32 = 64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Concat {
    /// ONNX `axis`; negative counts from the end.
    pub axis: i64,
}

crate::wgsl_struct! {
    pub(crate) struct ConcatParams {
        n: u32,
        chunk: u32,
        out_chunk: u32,
        offset: u32,
    }
}

impl Concat {
    fn axis_of(&self, rank: usize) -> Result<usize> {
        normalize_axis("Concat", self.axis, rank)
    }
}

impl Op for Concat {
    crate::op_name!("Concat");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        let first = inputs
            .first()
            .ok_or_else(|| Error::invalid("Concat", "needs at least one input"))?;
        let a = self.axis_of(first.len())?;
        let mut out = first.to_vec();
        out[a] = 0;
        for (i, s) in inputs.iter().enumerate() {
            if s.len() != first.len() || (0..s.len()).any(|d| d != a && s[d] != first[d]) {
                let mut want: Vec<String> = first.iter().map(|d| d.to_string()).collect();
                want[a] = "*".into();
                return Err(Error::shape(
                    "Concat",
                    format!("input {i}"),
                    format!("[{}] (axis {a} free)", want.join(", ")),
                    shape_str(s),
                ));
            }
            out[a] += s[a];
        }
        non_empty("Concat", "output", &out)?;
        fits_u32("Concat", "output", &out)?;
        Ok(vec![out])
    }
    fn output_dtype(&self, _i: usize) -> DType {
        // The executor passes inputs' dtype through; f32 is the default for a standalone call.
        DType::F32
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let out = self.output_shapes(&shapes(inputs))?.remove(0);
        if outputs[0].shape != out {
            return Err(Error::shape(
                "Concat",
                "output",
                shape_str(&out),
                shape_str(&outputs[0].shape),
            ));
        }
        let a = self.axis_of(out.len())?;
        let inner = numel(&out[a + 1..]);
        let p = ctx.pipeline(&shader!("concat"), "main", &[])?;
        let run = ctx.pipeline(&shader!("concat_run"), "main", &[])?;
        let mut prepared = Prepared::default();
        let mut offset = 0;
        for (i, x) in inputs.iter().enumerate() {
            if x.numel() > 0 {
                if x.dtype != outputs[0].dtype {
                    return Err(Error::invalid(
                        "Concat",
                        format!(
                            "input {i} is {:?}, the output {:?}",
                            x.dtype, outputs[0].dtype
                        ),
                    ));
                }
                let n = x.numel() as u32;
                let params = ConcatParams {
                    n,
                    chunk: (x.shape[a] * inner) as u32,
                    out_chunk: (out[a] * inner) as u32,
                    offset: (offset * inner) as u32,
                };
                // Runs of 16 words that never cross a chunk: the vec4 fast path.
                let fast =
                    params.chunk % 16 == 0 && params.out_chunk % 4 == 0 && params.offset % 4 == 0;
                let (pipe, params, groups) = if fast {
                    let v4 = ConcatParams {
                        n: n / 4,
                        chunk: params.chunk / 4,
                        out_chunk: params.out_chunk / 4,
                        offset: params.offset / 4,
                    };
                    (&run, v4, n.div_ceil(16 * RUN_WG))
                } else {
                    (&p, params, n.div_ceil(WG))
                };
                prepared.dispatches.push(dispatch_grid(
                    ctx,
                    "Concat",
                    pipe,
                    &[x, outputs[0]],
                    &params,
                    groups,
                )?);
            }
            offset += x.shape[a];
        }
        Ok(prepared)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let out = self.output_shapes(&shapes(inputs))?.remove(0);
        let a = self.axis_of(out.len())?;
        let outer = numel(&out[..a]);
        let inner = numel(&out[a + 1..]);
        let mut data = Vec::with_capacity(numel(&out));
        for o in 0..outer {
            for x in inputs {
                let chunk = x.shape[a] * inner;
                data.extend_from_slice(&x.data[o * chunk..(o + 1) * chunk]);
            }
        }
        Ok(vec![Tensor { shape: out, data }])
    }
}

// ---- The graph node: ONNX `Concat` is this op (either dtype when folded) ----

use crate::ops::layout::concat_cpu;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::{Data, HostTensor};

impl Concat {
    pub fn from_onnx(n: &OnnxNode) -> Built<Concat> {
        Ok(Concat {
            axis: n.attrs.int("axis", 0),
        })
    }
}

fn concat_data<T: Copy>(parts: &[(Vec<T>, &[usize])], axis: usize) -> Vec<T> {
    let views: Vec<(&[T], &[usize])> = parts.iter().map(|(d, s)| (d.as_slice(), *s)).collect();
    concat_cpu(&views, axis)
}

impl GraphOp for Concat {
    crate::node_kind!("Concat");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let first = cx.input(0)?;
        let a = cx.axis(self.axis, first.shape.len())?;
        let mut out = first.shape.to_vec();
        out[a] = 0;
        for i in 0..cx.inputs.len() {
            let s = cx.shape(i)?;
            if s.len() != first.shape.len()
                || (0..s.len()).any(|d| d != a && s[d] != first.shape[d])
            {
                return Err(cx.err(format!(
                    "input {i} has shape {s:?}, which does not match {:?} off axis {a}",
                    first.shape
                )));
            }
            out[a] += s[a];
        }
        Ok(vec![(out, first.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let all: Option<Vec<&HostTensor>> = (0..cx.inputs.len()).map(|i| cx.konst(i)).collect();
        let Some(all) = all else { return Ok(None) };
        let a = cx.axis(self.axis, all[0].shape.len())?;
        let data = match cx.out_dtype(0) {
            DType::I64 => Data::I64(concat_data(
                &all.iter()
                    .map(|t| (t.as_i64(), t.shape.as_slice()))
                    .collect::<Vec<_>>(),
                a,
            )),
            _ => Data::F32(concat_data(
                &all.iter()
                    .map(|t| (t.as_f32(), t.shape.as_slice()))
                    .collect::<Vec<_>>(),
                a,
            )),
        };
        Ok(Some(vec![HostTensor {
            shape: cx.out_shape(0).to_vec(),
            data,
        }]))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let a = cx.axis(self.axis, cx.shape(0)?.len())?;
        let op = Concat { axis: a as i64 };
        Ok(vec![Kernel::over_present(op, cx)])
    }
}
