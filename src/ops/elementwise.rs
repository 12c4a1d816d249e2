//! Elementwise ops: unary activations (ReLU, LeakyReLU, Clip, Sigmoid, Tanh, Erf, GELU, Sqrt, ...)
//! and binary arithmetic with numpy broadcasting (Add, Sub, Mul, Div, Pow, Max, Min).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::{dispatch_grid, expect_inputs, non_empty, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, Tensor};

const WG: u32 = 256;
/// unary.wgsl's and binary.wgsl's `main_v4` workgroup size (4 vec4s per invocation).
const UNARY_V4_WG: u32 = 16;
const MAX_RANK: usize = 8;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Unary {
    Relu,
    LeakyRelu {
        alpha: f32,
    },
    Clip {
        min: f32,
        max: f32,
    },
    Sigmoid,
    Tanh,
    Erf,
    /// GELU with the exact erf form.
    Gelu,
    /// GELU with the tanh approximation (ONNX `approximate="tanh"`).
    GeluTanh,
    Sqrt,
    Neg,
    Exp,
    Abs,
    Identity,
    /// alpha * x + beta
    Affine {
        alpha: f32,
        beta: f32,
    },
}

impl Unary {
    fn code(&self) -> (u32, f32, f32) {
        match *self {
            Unary::Relu => (0, 0.0, 0.0),
            Unary::LeakyRelu { alpha } => (1, alpha, 0.0),
            Unary::Clip { min, max } => (2, min, max),
            Unary::Sigmoid => (3, 0.0, 0.0),
            Unary::Tanh => (4, 0.0, 0.0),
            Unary::Erf => (5, 0.0, 0.0),
            Unary::Gelu => (6, 0.0, 0.0),
            Unary::GeluTanh => (7, 0.0, 0.0),
            Unary::Sqrt => (8, 0.0, 0.0),
            Unary::Neg => (9, 0.0, 0.0),
            Unary::Exp => (10, 0.0, 0.0),
            Unary::Abs => (11, 0.0, 0.0),
            Unary::Identity => (12, 0.0, 0.0),
            Unary::Affine { alpha, beta } => (13, alpha, beta),
        }
    }

    /// The scalar function, shared by the CPU twin and other ops' epilogue twins.
    pub fn apply(&self, v: f32) -> f32 {
        match *self {
            Unary::Relu => v.max(0.0),
            Unary::LeakyRelu { alpha } => {
                if v >= 0.0 {
                    v
                } else {
                    v * alpha
                }
            }
            Unary::Clip { min, max } => v.max(min).min(max),
            Unary::Sigmoid => 1.0 / (1.0 + (-v).exp()),
            Unary::Tanh => v.tanh(),
            Unary::Erf => erf(v as f64) as f32,
            Unary::Gelu => 0.5 * v * (1.0 + erf(v as f64 / std::f64::consts::SQRT_2) as f32),
            Unary::GeluTanh => 0.5 * v * (1.0 + (0.797_884_6 * (v + 0.044715 * v * v * v)).tanh()),
            Unary::Sqrt => v.sqrt(),
            Unary::Neg => -v,
            Unary::Exp => v.exp(),
            Unary::Abs => v.abs(),
            Unary::Identity => v,
            Unary::Affine { alpha, beta } => alpha * v + beta,
        }
    }
}

/// erf in f64 (W. J. Cody's rational approximations are overkill here; this series/continued
/// fraction pair is accurate to ~1e-15, an independent reference for the shader's A&S formula).
pub fn erf(x: f64) -> f64 {
    if x.abs() < 2.5 {
        // Maclaurin series: erf x = 2/sqrt(pi) * sum (-1)^n x^(2n+1) / (n! (2n+1))
        let mut sum: f64 = 0.0;
        let mut term: f64 = x;
        let x2 = x * x;
        let mut n = 0.0;
        while term.abs() > 1e-17 * sum.abs().max(1e-300) || n < 3.0 {
            sum += term / (2.0 * n + 1.0);
            n += 1.0;
            term *= -x2 / n;
            if n > 200.0 {
                break;
            }
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    } else {
        // Continued fraction for erfc, good for |x| >= 2.5.
        let a = x.abs();
        let mut f = 0.0;
        for k in (1..60).rev() {
            f = (k as f64 * 0.5) / (a + f);
        }
        let erfc = (-a * a).exp() / std::f64::consts::PI.sqrt() / (a + f);
        (1.0 - erfc).copysign(x)
    }
}

crate::wgsl_struct! {
    pub(crate) struct UnaryParams {
        n: u32,
        alpha: f32,
        beta: f32,
        _pad: u32,
    }
}

impl Op for Unary {
    fn name(&self) -> &str {
        "Unary"
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("Unary", inputs.len(), 1, 1)?;
        non_empty("Unary", "x", inputs[0])?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let (code, alpha, beta) = self.code();
        let numel = inputs[0].numel();
        // Whole vec4s: the vec4 entry, 16 elements per invocation (a quarter of the loads).
        let v4 = numel % 4 == 0;
        let (entry, n, groups) = if v4 {
            let n4 = (numel / 4) as u32;
            ("main_v4", n4, n4.div_ceil(4 * UNARY_V4_WG))
        } else {
            ("main", numel as u32, (numel as u32).div_ceil(WG))
        };
        let p = ctx.pipeline(&shader!("unary"), entry, &[("OP", code as f64)])?;
        let params = UnaryParams {
            n,
            alpha,
            beta,
            _pad: 0,
        };
        dispatch_grid(
            ctx,
            format!("{self:?}"),
            &p,
            &[inputs[0], outputs[0]],
            &params,
            groups,
        )
        .map(Prepared::one)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        Ok(vec![Tensor {
            shape: x.shape.clone(),
            data: x.data.iter().map(|&v| self.apply(v)).collect(),
        }])
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Max,
    Min,
}

impl Binary {
    pub fn apply(&self, x: f32, y: f32) -> f32 {
        match self {
            Binary::Add => x + y,
            Binary::Sub => x - y,
            Binary::Mul => x * y,
            Binary::Div => x / y,
            Binary::Pow => x.powf(y),
            Binary::Max => x.max(y),
            Binary::Min => x.min(y),
        }
    }
    fn code(&self) -> u32 {
        *self as u32
    }
}

/// The numpy broadcast of two shapes, or an error naming both.
pub fn broadcast_shape(op: &str, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    crate::ops::node::broadcast(a, b).ok_or_else(|| {
        Error::shape(
            op,
            "b",
            format!("a shape broadcastable with {a:?}"),
            format!("{b:?}"),
        )
    })
}

/// Element strides of `shape` laid over `out` (broadcast dimensions get stride 0).
pub fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let rank = out.len();
    let mut strides = vec![0; rank];
    let mut s = 1;
    for i in (0..shape.len()).rev() {
        let o = i + rank - shape.len();
        strides[o] = if shape[i] == 1 { 0 } else { s };
        s *= shape[i];
    }
    strides
}

crate::wgsl_struct! {
    pub(crate) struct BinaryParams {
        n: u32,
        rank: u32,
        _pad: [u32; 2],
        shape: [u32; MAX_RANK],
        a_strides: [u32; MAX_RANK],
        b_strides: [u32; MAX_RANK],
    }
}

impl Op for Binary {
    fn name(&self) -> &str {
        "Binary"
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("Binary", inputs.len(), 2, 2)?;
        non_empty("Binary", "a", inputs[0])?;
        non_empty("Binary", "b", inputs[1])?;
        let out = broadcast_shape(&format!("{self:?}"), inputs[0], inputs[1])?;
        if out.len() > MAX_RANK {
            return Err(Error::shape(
                format!("{self:?}"),
                "a",
                format!("rank <= {MAX_RANK}"),
                format!("{out:?}"),
            ));
        }
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let out = &outputs[0].shape;
        if inputs[0].shape == *out && inputs[1].shape == *out && numel(out) % 4 == 0 {
            // Same shapes, whole vec4s: the vec4 entry (a quarter of the loads, no decode).
            let n4 = (numel(out) / 4) as u32;
            let params = BinaryParams {
                n: n4,
                rank: 1,
                _pad: [0; 2],
                shape: [1; MAX_RANK],
                a_strides: [0; MAX_RANK],
                b_strides: [0; MAX_RANK],
            };
            let p = ctx.pipeline(&shader!("binary"), "main_v4", &[("OP", self.code() as f64)])?;
            let d = dispatch_grid(
                ctx,
                format!("{self:?}"),
                &p,
                &[inputs[0], inputs[1], outputs[0]],
                &params,
                n4.div_ceil(4 * UNARY_V4_WG),
            )?;
            return Ok(Prepared::one(d));
        }
        let (sa, sb) = (
            broadcast_strides(&inputs[0].shape, out),
            broadcast_strides(&inputs[1].shape, out),
        );
        let run = crate::ops::last_axis_run(out);
        let mut params = BinaryParams {
            n: (numel(out) / run) as u32,
            rank: out.len().max(1) as u32,
            _pad: [0; 2],
            shape: [1; MAX_RANK],
            a_strides: [0; MAX_RANK],
            b_strides: [0; MAX_RANK],
        };
        for i in 0..out.len() {
            params.shape[i] = out[i] as u32;
            params.a_strides[i] = sa[i] as u32;
            params.b_strides[i] = sb[i] as u32;
        }
        let p = ctx.pipeline(
            &shader!("binary"),
            "main",
            &[("OP", self.code() as f64), ("RUN", run as f64)],
        )?;
        dispatch_grid(
            ctx,
            format!("{self:?}"),
            &p,
            &[inputs[0], inputs[1], outputs[0]],
            &params,
            params.n.div_ceil(WG),
        )
        .map(Prepared::one)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (a, b) = (inputs[0], inputs[1]);
        let out = broadcast_shape(&format!("{self:?}"), &a.shape, &b.shape)?;
        let (sa, sb) = (
            broadcast_strides(&a.shape, &out),
            broadcast_strides(&b.shape, &out),
        );
        let n = numel(&out);
        let mut data = Vec::with_capacity(n);
        for i in 0..n {
            let (mut rem, mut ia, mut ib) = (i, 0, 0);
            for d in (0..out.len()).rev() {
                let c = rem % out[d];
                rem /= out[d];
                ia += c * sa[d];
                ib += c * sb[d];
            }
            data.push(self.apply(a.data[ia], b.data[ib]));
        }
        Ok(vec![Tensor { shape: out, data }])
    }
}

// ---- The graph nodes: the unary and binary ONNX ops are these enums themselves ----

use crate::ops::layout::Strided;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::{Data, HostTensor};

impl Unary {
    /// The ONNX unary ops (Clip's bounds are inputs since opset 11: `infer` reads them).
    pub fn from_onnx(n: &OnnxNode) -> Built<Unary> {
        Ok(match n.op_type {
            "Relu" => Unary::Relu,
            "LeakyRelu" => Unary::LeakyRelu {
                alpha: n.attrs.float("alpha", 0.01),
            },
            "Clip" => Unary::Clip {
                min: f32::NEG_INFINITY,
                max: f32::INFINITY,
            },
            "Sqrt" => Unary::Sqrt,
            "Erf" => Unary::Erf,
            "Sigmoid" => Unary::Sigmoid,
            "Tanh" => Unary::Tanh,
            "Gelu" => match n.attrs.string("approximate").as_deref() {
                None | Some("none") => Unary::Gelu,
                Some("tanh") => Unary::GeluTanh,
                Some(o) => return Err(format!("approximate `{o}`")),
            },
            other => return Err(format!("{other} is not a unary op")),
        })
    }

    /// The activations the conv and matmul epilogues apply.
    pub fn fuses_into_epilogue(&self) -> bool {
        matches!(
            self,
            Unary::Relu | Unary::LeakyRelu { .. } | Unary::Clip { .. }
        )
    }
}

impl GraphOp for Unary {
    fn kind(&self) -> &'static str {
        match self {
            Unary::Relu => "Relu",
            Unary::LeakyRelu { .. } => "LeakyRelu",
            Unary::Clip { .. } => "Clip",
            Unary::Sigmoid => "Sigmoid",
            Unary::Tanh => "Tanh",
            Unary::Erf => "Erf",
            Unary::Gelu | Unary::GeluTanh => "Gelu",
            Unary::Sqrt => "Sqrt",
            Unary::Neg => "Neg",
            Unary::Exp => "Exp",
            Unary::Abs => "Abs",
            Unary::Identity => "Identity",
            Unary::Affine { .. } => "Affine",
        }
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        if let Unary::Clip { min, max } = self {
            if let Some(v) = cx.const_floats(1, "min")? {
                *min = v.first().copied().unwrap_or(f32::NEG_INFINITY);
            }
            if let Some(v) = cx.const_floats(2, "max")? {
                *max = v.first().copied().unwrap_or(f32::INFINITY);
            }
        }
        let x = cx.input(0)?;
        Ok(vec![(x.shape.to_vec(), x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(x) = cx.konst(0) else {
            return Ok(None);
        };
        let data = x.as_f32().iter().map(|&v| self.apply(v)).collect();
        Ok(Some(vec![HostTensor::f32(cx.out_shape(0).to_vec(), data)]))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0])])
    }
}

impl Binary {
    pub fn from_onnx(n: &OnnxNode) -> Built<Binary> {
        Ok(match n.op_type {
            "Add" => Binary::Add,
            "Sub" => Binary::Sub,
            "Mul" => Binary::Mul,
            "Div" => Binary::Div,
            "Pow" => Binary::Pow,
            "Max" => Binary::Max,
            "Min" => Binary::Min,
            other => return Err(format!("{other} is not a binary op")),
        })
    }

    /// The integer form (folded shape arithmetic).
    pub fn apply_i64(&self, x: i64, y: i64) -> i64 {
        match self {
            Binary::Add => x.wrapping_add(y),
            Binary::Sub => x.wrapping_sub(y),
            Binary::Mul => x.wrapping_mul(y),
            // ONNX integer Div truncates toward zero; a zero divisor yields 0 rather than a panic.
            Binary::Div => x.checked_div(y).unwrap_or(0),
            Binary::Pow => {
                if y < 0 {
                    0
                } else {
                    x.wrapping_pow(y.min(u32::MAX as i64) as u32)
                }
            }
            Binary::Max => x.max(y),
            Binary::Min => x.min(y),
        }
    }
}

/// Per input, the input element each output element reads under numpy broadcasting.
pub fn broadcast_offsets(out: &[usize], ins: &[&[usize]]) -> Vec<Vec<usize>> {
    let n: usize = out.iter().product();
    ins.iter()
        .map(|s| Strided::broadcast(s, out).offsets(n))
        .collect()
}

impl GraphOp for Binary {
    fn kind(&self) -> &'static str {
        match self {
            Binary::Add => "Add",
            Binary::Sub => "Sub",
            Binary::Mul => "Mul",
            Binary::Div => "Div",
            Binary::Pow => "Pow",
            Binary::Max => "Max",
            Binary::Min => "Min",
        }
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        Ok(vec![(cx.broadcast(x.shape, cx.shape(1)?)?, x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let (Some(a), Some(b)) = (cx.konst(0), cx.konst(1)) else {
            return Ok(None);
        };
        let o = cx.out_shape(0);
        let idx = broadcast_offsets(o, &[&a.shape, &b.shape]);
        let pairs = idx[0].iter().zip(&idx[1]);
        let data = match (&a.data, &b.data) {
            (Data::I64(x), Data::I64(y)) => {
                Data::I64(pairs.map(|(&i, &j)| self.apply_i64(x[i], y[j])).collect())
            }
            _ => {
                let (x, y) = (a.as_f32(), b.as_f32());
                Data::F32(pairs.map(|(&i, &j)| self.apply(x[i], y[j])).collect())
            }
        };
        Ok(Some(vec![HostTensor {
            shape: o.to_vec(),
            data,
        }]))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, [0, 1])])
    }
}
