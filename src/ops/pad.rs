//! Pad: modes constant, reflect, edge and wrap (wrap from opset 19). `pads` (begin pads of every
//! axis, then end pads; negative ones crop), `constant_value` and `axes` (opset 18) are inputs
//! 1..3 from opset 11, read on the host; attributes `pads` / `value` before. One kernel
//! (shaders/pad.wgsl) maps every output element to its source; the CPU twin and folding (either
//! dtype) map the same way.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::layout::{ranked, step_index, MAX_RANK};
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::{cpu_one, dispatch_io, one_output, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, Data, HostTensor, Tensor};

const WG: u32 = 256;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PadMode {
    Constant,
    Reflect,
    Edge,
    Wrap,
}

/// The kernel: `pads` per axis (begin, end), resolved against the input's rank.
#[derive(Clone, Debug, PartialEq)]
pub struct Pad {
    pub mode: PadMode,
    /// [begin_0, .., begin_r-1, end_0, .., end_r-1], as ONNX orders them.
    pub pads: Vec<i64>,
    pub value: f32,
}

crate::wgsl_struct! {
    pub(crate) struct PadParams {
        n: u32, rank: u32, value: f32, _p: u32,
        out_shape: [u32; MAX_RANK], in_shape: [u32; MAX_RANK],
        begin: [i32; MAX_RANK],
    }
}

/// Coordinate `c` of an axis of size `d` in the input, by mode; None: the constant.
fn source(mode: PadMode, c: i64, d: i64) -> Option<i64> {
    if (0..d).contains(&c) {
        return Some(c);
    }
    match mode {
        PadMode::Constant => None,
        PadMode::Edge => Some(c.clamp(0, d - 1)),
        PadMode::Wrap => Some(c.rem_euclid(d)),
        PadMode::Reflect if d == 1 => Some(0),
        PadMode::Reflect => {
            let m = c.rem_euclid(2 * (d - 1));
            Some(if m >= d { 2 * (d - 1) - m } else { m })
        }
    }
}

impl Pad {
    pub fn out_shape(&self, x: &[usize]) -> std::result::Result<Vec<usize>, String> {
        let r = x.len();
        if self.pads.len() != 2 * r {
            return Err(format!(
                "pads {:?} must have 2 x rank = {} values for input {x:?}",
                self.pads,
                2 * r
            ));
        }
        if r > MAX_RANK {
            return Err(format!("rank {r} (at most {MAX_RANK})"));
        }
        let mut out = Vec::with_capacity(r);
        for k in 0..r {
            let d = x[k] as i64 + self.pads[k] + self.pads[k + r];
            if d < 0 {
                return Err(format!(
                    "pads {:?} crop axis {k} of {x:?} below zero",
                    self.pads
                ));
            }
            if d > 0 && x[k] == 0 && self.mode != PadMode::Constant {
                return Err(format!(
                    "{:?} padding of the empty axis {k} of {x:?}",
                    self.mode
                ));
            }
            out.push(d as usize);
        }
        Ok(out)
    }

    /// For every output element, its source element (None: the constant).
    pub fn sources(&self, x: &[usize]) -> Result<Vec<Option<usize>>> {
        let out = self.out_shape(x).map_err(|m| Error::invalid("Pad", m))?;
        let r = x.len();
        let n = numel(&out);
        let mut idx = vec![0usize; r];
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            let mut s = Some(0i64);
            for k in 0..r {
                let c = source(self.mode, idx[k] as i64 - self.pads[k], x[k] as i64);
                s = match (s, c) {
                    (Some(s), Some(c)) => Some(s * x[k] as i64 + c),
                    _ => None,
                };
            }
            v.push(s.map(|s| s as usize));
            step_index(&mut idx, &out);
        }
        Ok(v)
    }

    fn apply<T: Copy>(&self, x: &[usize], data: &[T], value: T) -> Result<Vec<T>> {
        Ok(self
            .sources(x)?
            .into_iter()
            .map(|s| s.map_or(value, |s| data[s]))
            .collect())
    }
}

/// The `mode` attribute's values.
const MODES: &[(&str, PadMode)] = &[
    ("constant", PadMode::Constant),
    ("reflect", PadMode::Reflect),
    ("edge", PadMode::Edge),
    ("wrap", PadMode::Wrap),
];

impl Op for Pad {
    crate::op_name!("Pad");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        one_output("Pad", inputs, |x| self.out_shape(x))
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let x = &inputs[0].shape;
        let out = self.output_shapes(&[x])?.remove(0);
        let n = numel(&out) as u32;
        if n == 0 {
            return Ok(Prepared::default());
        }
        let r = x.len();
        let p = PadParams {
            n,
            rank: r as u32,
            value: self.value,
            _p: 0,
            out_shape: ranked(out.iter().map(|&d| d as u32), 1),
            in_shape: ranked(x.iter().map(|&d| d as u32), 1),
            begin: ranked(self.pads[..r].iter().map(|&b| b as i32), 0),
        };
        let mode = match self.mode {
            PadMode::Constant => 0,
            PadMode::Reflect => 1,
            PadMode::Edge => 2,
            PadMode::Wrap => 3,
        };
        let pipe = ctx.pipeline(&shader!("pad"), "main", &[("MODE", mode as f64)])?;
        dispatch_io(ctx, "Pad", &pipe, (inputs, outputs), &p, n.div_ceil(WG))
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        cpu_one(self, inputs, |x| self.apply(&x.shape, &x.data, self.value))
    }
}

// ---- The graph node: ONNX `Pad` (pads, constant_value and axes resolved by `infer`) ----

#[derive(Clone, Debug, PartialEq)]
pub struct PadNode {
    pub mode: PadMode,
    /// Opset < 11: the `pads` and `value` attributes; else resolved from inputs 1..3.
    pub pads: Vec<i64>,
    pub value: f64,
    pub from_inputs: bool,
}

impl PadNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<PadNode> {
        let mode = n.choice("mode", "constant", MODES)?;
        if mode == PadMode::Wrap && n.opset < 19 {
            return Err(format!(
                "mode `wrap` is defined from opset 19 (this model: {})",
                n.opset
            ));
        }
        let from_inputs = n.opset >= 11;
        Ok(PadNode {
            mode,
            pads: if from_inputs {
                Vec::new()
            } else {
                n.attrs.ints("pads").unwrap_or_default()
            },
            value: if from_inputs {
                0.0
            } else {
                n.attrs.float("value", 0.0) as f64
            },
            from_inputs,
        })
    }

    fn kernel(&self) -> Pad {
        Pad {
            mode: self.mode,
            pads: self.pads.clone(),
            value: self.value as f32,
        }
    }
}

impl GraphOp for PadNode {
    crate::node_kind!("Pad", host: 1, 2, 3);
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let r = x.shape.len();
        if self.from_inputs {
            let pads = cx.required_ints(1, "pads")?;
            let axes = match cx.const_ints(3, "axes")? {
                Some(a) => cx.axes(&a, r)?,
                None => (0..r).collect(),
            };
            if pads.len() != 2 * axes.len() {
                return Err(cx.err(format!(
                    "pads {pads:?} must have 2 values per padded axis ({} axes)",
                    axes.len()
                )));
            }
            let mut full = vec![0i64; 2 * r];
            for (j, &a) in axes.iter().enumerate() {
                full[a] = pads[j];
                full[a + r] = pads[j + axes.len()];
            }
            self.pads = full;
            if let Some(t) = cx.konst(2) {
                self.value = match &t.data {
                    Data::F32(v) => v.first().copied().unwrap_or(0.0) as f64,
                    Data::I64(v) => v.first().copied().unwrap_or(0) as f64,
                };
            } else if cx.has(2) {
                cx.const_floats(2, "constant_value")?;
            }
        }
        let out = self.kernel().out_shape(x.shape).map_err(|m| cx.err(m))?;
        Ok(vec![(out, x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let k = self.kernel();
        cx.fold_one(|x| {
            Ok(match &x.data {
                Data::F32(v) => Data::F32(k.apply(&x.shape, v, self.value as f32)?),
                Data::I64(v) => Data::I64(k.apply(&x.shape, v, self.value as i64)?),
            })
        })
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(self.kernel(), [0])])
    }
}
