//! Elementwise ops: unary activations and math (ReLU, LeakyReLU, Clip, Sigmoid, Tanh, Erf, GELU,
//! Sqrt, HardSigmoid, HardSwish, Elu, Selu, Celu, Softplus, Softsign, Mish, Log, Floor, Round,
//! Sin, ...), binary arithmetic with numpy broadcasting (Add, Sub, Mul, Div, Pow, Max, Min,
//! PRelu, Mod), the comparisons and logic (Equal, Less, LessOrEqual, Greater, GreaterOrEqual,
//! And, Or, Xor, Not: bools are exact 0.0 / 1.0 floats on the GPU, int64 in the graph) and the
//! variadic Sum, Mean, Max, Min (a chain of binary kernels).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::{dispatch_grid, expect_inputs, non_empty, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, DType, GpuTensor, Tensor};

const WG: u32 = 256;
/// unary.wgsl's and binary.wgsl's `main_v4` workgroup size (4 vec4s per invocation).
const UNARY_V4_WG: u32 = 16;
use crate::ops::layout::{check_rank, ranked, MAX_RANK};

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
    /// max(0, min(1, alpha * x + beta))
    HardSigmoid {
        alpha: f32,
        beta: f32,
    },
    /// x * max(0, min(1, x / 6 + 1 / 2))
    HardSwish,
    /// x for x > 0, else alpha * (exp(x) - 1)
    Elu {
        alpha: f32,
    },
    /// gamma * (x for x > 0, else alpha * (exp(x) - 1))
    Selu {
        alpha: f32,
        gamma: f32,
    },
    /// max(0, x) + min(0, alpha * (exp(x / alpha) - 1)); alpha != 0
    Celu {
        alpha: f32,
    },
    /// log(1 + exp(x))
    Softplus,
    /// x / (1 + |x|)
    Softsign,
    /// x * tanh(softplus(x))
    Mish,
    Log,
    Reciprocal,
    Floor,
    Ceil,
    /// Round half to even (ONNX `Round`).
    Round,
    Sign,
    Sin,
    Cos,
    /// Logical not of a bool (ONNX `Not`): 1 for 0, else 0.
    Not,
    /// 1 for nonzero (NaN included), else 0: a cast to bool.
    ToBool,
    /// x * sigmoid(x) (SiLU, swish): no ONNX op; the fused forms' canonical name.
    Silu,
}

impl Unary {
    /// (shader code, alpha, beta): common/unary_fns.wgsl's function and its parameters.
    pub(crate) fn code(&self) -> (u32, f32, f32) {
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
            Unary::HardSigmoid { alpha, beta } => (14, alpha, beta),
            Unary::HardSwish => (15, 0.0, 0.0),
            Unary::Elu { alpha } => (16, alpha, 0.0),
            Unary::Selu { alpha, gamma } => (17, alpha, gamma),
            Unary::Celu { alpha } => (18, alpha, 0.0),
            Unary::Softplus => (19, 0.0, 0.0),
            Unary::Softsign => (20, 0.0, 0.0),
            Unary::Mish => (21, 0.0, 0.0),
            Unary::Log => (22, 0.0, 0.0),
            Unary::Reciprocal => (23, 0.0, 0.0),
            Unary::Floor => (24, 0.0, 0.0),
            Unary::Ceil => (25, 0.0, 0.0),
            Unary::Round => (26, 0.0, 0.0),
            Unary::Sign => (27, 0.0, 0.0),
            Unary::Sin => (28, 0.0, 0.0),
            Unary::Cos => (29, 0.0, 0.0),
            Unary::Not => (30, 0.0, 0.0),
            Unary::ToBool => (31, 0.0, 0.0),
            Unary::Silu => (32, 0.0, 0.0),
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
            Unary::HardSigmoid { alpha, beta } => (alpha * v + beta).clamp(0.0, 1.0),
            Unary::HardSwish => v * (v / 6.0 + 0.5).clamp(0.0, 1.0),
            Unary::Elu { alpha } => {
                if v > 0.0 {
                    v
                } else {
                    alpha * v.exp_m1()
                }
            }
            Unary::Selu { alpha, gamma } => gamma * if v > 0.0 { v } else { alpha * v.exp_m1() },
            Unary::Celu { alpha } => v.max(0.0) + (alpha * (v / alpha).exp_m1()).min(0.0),
            Unary::Softplus => softplus(v),
            Unary::Softsign => v / (1.0 + v.abs()),
            Unary::Mish => v * softplus(v).tanh(),
            Unary::Log => v.ln(),
            Unary::Reciprocal => 1.0 / v,
            Unary::Floor => v.floor(),
            Unary::Ceil => v.ceil(),
            Unary::Round => v.round_ties_even(),
            Unary::Sign => {
                if v > 0.0 {
                    1.0
                } else if v < 0.0 {
                    -1.0
                } else {
                    v // 0, -0 and NaN stay
                }
            }
            Unary::Sin => v.sin(),
            Unary::Cos => v.cos(),
            Unary::Not => bool_f32(v == 0.0),
            Unary::ToBool => bool_f32(v != 0.0),
            Unary::Silu => v / (1.0 + (-v).exp()),
        }
    }

    /// The integer form (folded int64 constants) of the ops ONNX defines on integers; None for
    /// the float-only ones.
    pub fn apply_i64(&self, v: i64) -> Option<i64> {
        Some(match *self {
            Unary::Relu => v.max(0),
            // Integer bounds arrive as floats (exact for the small int types ONNX clips).
            Unary::Clip { min, max } => (v as f64).max(min as f64).min(max as f64) as i64,
            Unary::Neg => v.wrapping_neg(),
            Unary::Abs => v.wrapping_abs(),
            Unary::Sign => v.signum(),
            Unary::Identity | Unary::Floor | Unary::Ceil | Unary::Round => v,
            Unary::Not => (v == 0) as i64,
            Unary::ToBool => (v != 0) as i64,
            _ => return None,
        })
    }
}

/// log(1 + exp(v)) without overflow: max(v, 0) + log1p(exp(-|v|)).
fn softplus(v: f32) -> f32 {
    v.max(0.0) + (-v.abs()).exp().ln_1p()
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
    crate::op_name!("Unary");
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
    crate::divides_elementwise!();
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
    /// x for x >= 0, else slope * x (the slope `b` broadcasts to x).
    PRelu,
    /// ONNX `Mod` with fmod = 0: the remainder takes the divisor's sign (Python's `%`).
    Mod,
    /// ONNX `Mod` with fmod = 1: C's fmod, the remainder takes the dividend's sign.
    Fmod,
    // The comparisons (float or integer inputs) and the logic ops (bool inputs): bool results,
    // 0.0 / 1.0 on the GPU.
    Equal,
    Less,
    LessOrEqual,
    Greater,
    GreaterOrEqual,
    And,
    Or,
    Xor,
}

/// A bool as the GPU holds it.
fn bool_f32(b: bool) -> f32 {
    if b {
        1.0
    } else {
        0.0
    }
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
            Binary::PRelu => {
                if x < 0.0 {
                    y * x
                } else {
                    x
                }
            }
            Binary::Mod => {
                let r = x % y;
                if r != 0.0 && (r < 0.0) != (y < 0.0) {
                    r + y
                } else if r == 0.0 {
                    0f32.copysign(y) // a zero remainder has the divisor's sign too
                } else {
                    r
                }
            }
            Binary::Fmod => x % y,
            Binary::Equal => bool_f32(x == y),
            Binary::Less => bool_f32(x < y),
            Binary::LessOrEqual => bool_f32(x <= y),
            Binary::Greater => bool_f32(x > y),
            Binary::GreaterOrEqual => bool_f32(x >= y),
            Binary::And => bool_f32(x != 0.0 && y != 0.0),
            Binary::Or => bool_f32(x != 0.0 || y != 0.0),
            Binary::Xor => bool_f32((x != 0.0) != (y != 0.0)),
        }
    }
    /// Comparisons and logic: the result is a bool.
    pub fn is_predicate(&self) -> bool {
        self.code() >= Binary::Equal.code()
    }
    /// And, Or, Xor: bool operands.
    pub fn is_logic(&self) -> bool {
        matches!(self, Binary::And | Binary::Or | Binary::Xor)
    }
    /// common/binary_fns.wgsl's code of the function.
    pub(crate) fn code(&self) -> u32 {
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

/// `out` and per-operand strides over it with size-1 axes dropped and neighbouring axes merged
/// wherever every operand steps through them as one (so a [N, C, 1, 1] operand on [N, C, H, W]
/// becomes [N * C, H * W] with strides [1, 0]): fewer axes to decode per element. At least one
/// axis remains.
pub fn merge_axes<const K: usize>(
    out: &[usize],
    strides: [Vec<i64>; K],
) -> (Vec<usize>, [Vec<i64>; K]) {
    let mut shape: Vec<usize> = Vec::new();
    let mut merged: [Vec<i64>; K] = std::array::from_fn(|_| Vec::new());
    for (d, &n) in out.iter().enumerate() {
        if n == 1 {
            continue;
        }
        // Axis d continues the previous kept axis when that one's stride is d's times n.
        let joins = !shape.is_empty()
            && (0..K).all(|k| merged[k].last() == Some(&(strides[k][d] * n as i64)));
        if joins {
            *shape.last_mut().unwrap() *= n;
            for k in 0..K {
                *merged[k].last_mut().unwrap() = strides[k][d];
            }
        } else {
            shape.push(n);
            for k in 0..K {
                merged[k].push(strides[k][d]);
            }
        }
    }
    if shape.is_empty() {
        shape.push(1);
        merged.iter_mut().for_each(|m| m.push(0));
    }
    (shape, merged)
}

/// Vec4s per invocation of the vec4 kernels that work along runs of an axis (binary.wgsl's
/// broadcast entries, group_norm.wgsl): up to 4 (16 elements), dividing the axis's vec4 count.
pub(crate) fn vec4_run(last: usize) -> usize {
    [4, 2, 1]
        .into_iter()
        .find(|r| (last / 4) % r == 0)
        .unwrap_or(1)
}

/// binary.wgsl's `main_b4` / `main_s4` workgroup size.
const BCAST4_WG: u32 = 64;

crate::wgsl_struct! {
    pub(crate) struct BinaryParams {
        n: u32, rank: u32, _pad: [u32; 2],
        shape: [u32; MAX_RANK],
        a_strides: [u32; MAX_RANK], b_strides: [u32; MAX_RANK],
    }
}

impl Op for Binary {
    crate::op_name!("Binary");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        expect_inputs("Binary", inputs.len(), 2, 2)?;
        non_empty("Binary", "a", inputs[0])?;
        non_empty("Binary", "b", inputs[1])?;
        let out = broadcast_shape(&format!("{self:?}"), inputs[0], inputs[1])?;
        check_rank(&format!("{self:?}"), "a", &out)?;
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
        let (shape, [sa, sb]) = merge_axes(
            out,
            [&inputs[0].shape, &inputs[1].shape].map(|s| {
                broadcast_strides(s, out)
                    .into_iter()
                    .map(|v| v as i64)
                    .collect()
            }),
        );
        let last = *shape.last().expect("merge_axes keeps one axis");
        let (la, lb) = (sa[shape.len() - 1], sb[shape.len() - 1]);
        // Whole vec4s along the last axis: a vec4 entry, RUN vec4s per invocation. Operands
        // contiguous along it load vec4s, one constant along it one scalar per run.
        let (entry, run, swap) = if last % 4 == 0 && la == 1 && lb == 1 {
            ("main_b4", vec4_run(last), false)
        } else if last % 4 == 0 && (la, lb) == (1, 0) {
            ("main_s4", vec4_run(last), false)
        } else if last % 4 == 0 && (la, lb) == (0, 1) {
            ("main_s4", vec4_run(last), true)
        } else {
            ("main", crate::ops::last_axis_run(&shape), false)
        };
        let elems = if entry == "main" { run } else { 4 * run };
        let (ka, kb) = if swap { (sb, sa) } else { (sa, sb) };
        let params = BinaryParams {
            n: (numel(out) / elems) as u32,
            rank: shape.len() as u32,
            _pad: [0; 2],
            shape: ranked(shape.iter().map(|&d| d as u32), 1),
            a_strides: ranked(ka.iter().map(|&s| s as u32), 0),
            b_strides: ranked(kb.iter().map(|&s| s as u32), 0),
        };
        let p = ctx.pipeline(
            &shader!("binary"),
            entry,
            &[
                ("OP", self.code() as f64),
                ("RUN", run as f64),
                ("SWAP", swap as u32 as f64),
            ],
        )?;
        let (x, y) = if swap {
            (inputs[1], inputs[0])
        } else {
            (inputs[0], inputs[1])
        };
        let wg = if entry == "main" { WG } else { BCAST4_WG };
        dispatch_grid(
            ctx,
            format!("{self:?}"),
            &p,
            &[x, y, outputs[0]],
            &params,
            params.n.div_ceil(wg),
        )
        .map(Prepared::one)
    }
    crate::divides_elementwise!();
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
    /// The ONNX unary ops (Clip's bounds are inputs since opset 11: `infer` reads them). Every
    /// form from opset 11 on has the same attributes (later versions only add types).
    pub fn from_onnx(n: &OnnxNode) -> Built<Unary> {
        let finite = |k: &str, default: f32| {
            let v = n.attrs.float(k, default);
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("attribute {k} = {v}: must be finite"))
            }
        };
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
            "HardSigmoid" => Unary::HardSigmoid {
                alpha: finite("alpha", 0.2)?,
                beta: finite("beta", 0.5)?,
            },
            "HardSwish" => Unary::HardSwish,
            "Elu" => Unary::Elu {
                alpha: finite("alpha", 1.0)?,
            },
            "Selu" => Unary::Selu {
                alpha: finite("alpha", 1.673_263_2)?,
                gamma: finite("gamma", 1.050_701)?,
            },
            "Celu" => {
                let alpha = finite("alpha", 1.0)?;
                if alpha == 0.0 {
                    return Err("attribute alpha = 0: Celu divides by alpha".into());
                }
                Unary::Celu { alpha }
            }
            "Softplus" => Unary::Softplus,
            "Softsign" => Unary::Softsign,
            "Mish" => Unary::Mish,
            "Neg" => Unary::Neg,
            "Abs" => Unary::Abs,
            "Exp" => Unary::Exp,
            "Log" => Unary::Log,
            "Reciprocal" => Unary::Reciprocal,
            "Floor" => Unary::Floor,
            "Ceil" => Unary::Ceil,
            "Round" => Unary::Round,
            "Sign" => Unary::Sign,
            "Sin" => Unary::Sin,
            "Cos" => Unary::Cos,
            "Not" => Unary::Not,
            other => return Err(format!("{other} is not a unary op")),
        })
    }

    /// The activations the conv and matmul epilogues apply (`Epilogue::codes`).
    pub fn fuses_into_epilogue(&self) -> bool {
        matches!(
            self,
            Unary::Relu
                | Unary::LeakyRelu { .. }
                | Unary::Clip { .. }
                | Unary::Sigmoid
                | Unary::Tanh
                | Unary::HardSigmoid { .. }
                | Unary::HardSwish
                | Unary::Silu
                | Unary::Gelu
                | Unary::GeluTanh
        )
    }
}

impl GraphOp for Unary {
    fn host_inputs(&self) -> &'static [usize] {
        match self {
            Unary::Clip { .. } => &[1, 2],
            _ => &[],
        }
    }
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
            Unary::HardSigmoid { .. } => "HardSigmoid",
            Unary::HardSwish => "HardSwish",
            Unary::Elu { .. } => "Elu",
            Unary::Selu { .. } => "Selu",
            Unary::Celu { .. } => "Celu",
            Unary::Softplus => "Softplus",
            Unary::Softsign => "Softsign",
            Unary::Mish => "Mish",
            Unary::Log => "Log",
            Unary::Reciprocal => "Reciprocal",
            Unary::Floor => "Floor",
            Unary::Ceil => "Ceil",
            Unary::Round => "Round",
            Unary::Sign => "Sign",
            Unary::Sin => "Sin",
            Unary::Cos => "Cos",
            Unary::Not => "Not",
            Unary::ToBool => "ToBool",
            Unary::Silu => "Silu",
        }
    }
    fn exact_ints(&self) -> bool {
        matches!(self, Unary::Not | Unary::ToBool)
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
        match self {
            Unary::Not if x.dtype != DType::I64 => Err(cx.err(format!(
                "input `{}` is {}; Not takes a bool tensor",
                x.name,
                x.dtype.name()
            ))),
            Unary::Not | Unary::ToBool => Ok(vec![(x.shape.to_vec(), DType::I64)]),
            _ => Ok(vec![(x.shape.to_vec(), x.dtype)]),
        }
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(x) = cx.konst(0) else {
            return Ok(None);
        };
        let shape = cx.out_shape(0).to_vec();
        if let Data::I64(v) = &x.data {
            let data: Option<Vec<i64>> = v.iter().map(|&v| self.apply_i64(v)).collect();
            return match data {
                Some(d) => Ok(Some(vec![HostTensor::i64(shape, d)])),
                None => Err(cx.err(format!("{} takes float tensors, not int64", self.kind()))),
            };
        }
        if self.exact_ints() {
            let data = x.as_f32().iter().map(|&v| self.apply(v) as i64).collect();
            return Ok(Some(vec![HostTensor::i64(shape, data)]));
        }
        let data = x.as_f32().iter().map(|&v| self.apply(v)).collect();
        Ok(Some(vec![HostTensor::f32(shape, data)]))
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
            "PRelu" => Binary::PRelu,
            "Mod" => match n.attrs.int("fmod", 0) {
                0 => Binary::Mod,
                1 => Binary::Fmod,
                v => return Err(format!("attribute fmod = {v}: must be 0 or 1")),
            },
            "Equal" => Binary::Equal,
            "Less" => Binary::Less,
            "LessOrEqual" => Binary::LessOrEqual,
            "Greater" => Binary::Greater,
            "GreaterOrEqual" => Binary::GreaterOrEqual,
            "And" => Binary::And,
            "Or" => Binary::Or,
            "Xor" => Binary::Xor,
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
            Binary::PRelu => {
                if x < 0 {
                    x.wrapping_mul(y)
                } else {
                    x
                }
            }
            // A zero divisor yields 0 rather than a panic (undefined in ONNX).
            Binary::Mod => match x.checked_rem(y) {
                Some(r) if r != 0 && (r < 0) != (y < 0) => r + y,
                Some(r) => r,
                None => 0,
            },
            Binary::Fmod => x.checked_rem(y).unwrap_or(0),
            Binary::Equal => (x == y) as i64,
            Binary::Less => (x < y) as i64,
            Binary::LessOrEqual => (x <= y) as i64,
            Binary::Greater => (x > y) as i64,
            Binary::GreaterOrEqual => (x >= y) as i64,
            Binary::And => (x != 0 && y != 0) as i64,
            Binary::Or => (x != 0 || y != 0) as i64,
            Binary::Xor => ((x != 0) != (y != 0)) as i64,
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
            Binary::PRelu => "PRelu",
            Binary::Mod | Binary::Fmod => "Mod",
            Binary::Equal => "Equal",
            Binary::Less => "Less",
            Binary::LessOrEqual => "LessOrEqual",
            Binary::Greater => "Greater",
            Binary::GreaterOrEqual => "GreaterOrEqual",
            Binary::And => "And",
            Binary::Or => "Or",
            Binary::Xor => "Xor",
        }
    }
    fn exact_ints(&self) -> bool {
        self.is_predicate()
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let out = cx.broadcast(x.shape, cx.shape(1)?)?;
        if self.is_logic() {
            for i in 0..2 {
                let t = cx.input(i)?;
                if t.dtype != DType::I64 {
                    return Err(cx.err(format!(
                        "input {i} (`{}`) is {}; {} takes bool tensors",
                        t.name,
                        t.dtype.name(),
                        self.kind()
                    )));
                }
            }
        }
        if self.is_predicate() {
            // bool, int64 in this runtime's dtype vocabulary
            return Ok(vec![(out, DType::I64)]);
        }
        if *self == Binary::PRelu && out != x.shape {
            // Unidirectional broadcasting: the slope broadcasts to X, never X to the slope.
            return Err(cx.err(format!(
                "slope shape {:?} does not broadcast to X's shape {:?}",
                cx.shape(1)?,
                x.shape
            )));
        }
        Ok(vec![(out, x.dtype)])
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
            _ if self.is_predicate() => {
                let (x, y) = (a.as_f32(), b.as_f32());
                Data::I64(
                    pairs
                        .map(|(&i, &j)| self.apply(x[i], y[j]) as i64)
                        .collect(),
                )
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

// ---- The variadic ONNX ops: Sum, Mean, Max, Min of 1..N inputs, numpy broadcasting ----

/// ONNX `Sum`, `Mean`, `Max`, `Min`: a left fold of the inputs with one binary op (Mean: Sum
/// scaled by 1/N). It lowers to a chain of [`Binary`] kernels through intermediates of the
/// partial broadcast shapes (two inputs: one Binary kernel), Mean's scale one [`Unary::Affine`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variadic {
    Sum,
    Mean,
    Max,
    Min,
}

impl Variadic {
    pub fn from_onnx(n: &OnnxNode) -> Built<Variadic> {
        Ok(match n.op_type {
            "Sum" => Variadic::Sum,
            "Mean" => Variadic::Mean,
            "Max" => Variadic::Max,
            "Min" => Variadic::Min,
            other => return Err(format!("{other} is not a variadic op")),
        })
    }
    /// The binary op each step of the fold applies.
    pub fn step(&self) -> Binary {
        match self {
            Variadic::Sum | Variadic::Mean => Binary::Add,
            Variadic::Max => Binary::Max,
            Variadic::Min => Binary::Min,
        }
    }
    fn out_shape(&self, inputs: &[&[usize]]) -> Result<Vec<usize>> {
        let mut out = inputs[0].to_vec();
        for s in &inputs[1..] {
            out = broadcast_shape(self.kind(), &out, s)?;
        }
        Ok(out)
    }
}

impl Op for Variadic {
    fn name(&self) -> &str {
        self.kind()
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        if inputs.is_empty() {
            return Err(Error::invalid(
                self.kind(),
                "expected at least 1 input, got 0",
            ));
        }
        for s in inputs {
            non_empty(self.kind(), "x", s)?;
        }
        let out = self.out_shape(inputs)?;
        check_rank(self.kind(), "x", &out)?;
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let n = inputs.len();
        let scale = (*self == Variadic::Mean).then(|| Unary::Affine {
            alpha: 1.0 / n as f32,
            beta: 0.0,
        });
        let mut prepared = Prepared {
            dispatches: Vec::new(),
            keep: Vec::new(),
        };
        // The partial result is input 0, then the latest intermediate; each step writes a new
        // intermediate, the last one the output itself unless Mean's scale follows.
        let mut temps: Vec<GpuTensor> = Vec::new();
        for k in 1..n {
            let a: &GpuTensor = temps.last().unwrap_or(inputs[0]);
            let dst = if k == n - 1 && scale.is_none() {
                None
            } else {
                let shape = broadcast_shape(self.kind(), &a.shape, &inputs[k].shape)?;
                Some(ctx.empty(&shape, DType::F32)?)
            };
            let p =
                self.step()
                    .prepare(ctx, &[a, inputs[k]], &[dst.as_ref().unwrap_or(outputs[0])])?;
            prepared.dispatches.extend(p.dispatches);
            prepared.keep.extend(p.keep);
            temps.extend(dst);
        }
        let a: &GpuTensor = temps.last().unwrap_or(inputs[0]);
        let tail = match scale {
            Some(s) => Some(s.prepare(ctx, &[a], outputs)?),
            // One input: a copy.
            None if n == 1 => Some(Unary::Identity.prepare(ctx, &[a], outputs)?),
            None => None,
        };
        if let Some(p) = tail {
            prepared.dispatches.extend(p.dispatches);
        }
        prepared.keep.extend(temps);
        Ok(prepared)
    }
    crate::divides_elementwise!();
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let mut acc = inputs[0].clone();
        for b in &inputs[1..] {
            acc = self.step().cpu(&[&acc, b])?.remove(0);
        }
        if *self == Variadic::Mean {
            let s = 1.0 / inputs.len() as f32;
            acc.data.iter_mut().for_each(|v| *v *= s);
        }
        Ok(vec![acc])
    }
}

impl GraphOp for Variadic {
    fn kind(&self) -> &'static str {
        match self {
            Variadic::Sum => "Sum",
            Variadic::Mean => "Mean",
            Variadic::Max => "Max",
            Variadic::Min => "Min",
        }
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.input(0)?;
        let mut out = x.shape.to_vec();
        for i in 1..cx.inputs.len() {
            out = cx.broadcast(&out, cx.shape(i)?)?;
        }
        if *self == Variadic::Mean && x.dtype != DType::F32 {
            return Err(cx.err("Mean takes float tensors"));
        }
        Ok(vec![(out, x.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(ins) = (0..cx.inputs.len())
            .map(|i| cx.konst(i))
            .collect::<Option<Vec<_>>>()
        else {
            return Ok(None);
        };
        let o = cx.out_shape(0);
        let shapes: Vec<&[usize]> = ins.iter().map(|t| t.shape.as_slice()).collect();
        let idx = broadcast_offsets(o, &shapes);
        let step = self.step();
        let data = if ins.iter().all(|t| matches!(t.data, Data::I64(_))) {
            let vals: Vec<Vec<i64>> = ins.iter().map(|t| t.as_i64()).collect();
            Data::I64(
                (0..numel(o))
                    .map(|e| {
                        (1..ins.len()).fold(vals[0][idx[0][e]], |acc, k| {
                            step.apply_i64(acc, vals[k][idx[k][e]])
                        })
                    })
                    .collect(),
            )
        } else {
            let vals: Vec<Vec<f32>> = ins.iter().map(|t| t.as_f32()).collect();
            let scale = if *self == Variadic::Mean {
                1.0 / ins.len() as f32
            } else {
                1.0
            };
            Data::F32(
                (0..numel(o))
                    .map(|e| {
                        let acc = (1..ins.len()).fold(vals[0][idx[0][e]], |acc, k| {
                            step.apply(acc, vals[k][idx[k][e]])
                        });
                        acc * scale
                    })
                    .collect(),
            )
        };
        Ok(Some(vec![HostTensor {
            shape: o.to_vec(),
            data,
        }]))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let n = (0..cx.inputs.len()).filter(|&i| cx.has(i)).count();
        if n != cx.inputs.len() {
            return Err(cx.err("an input is omitted (empty name)"));
        }
        if n == 2 && *self != Variadic::Mean {
            return Ok(vec![Kernel::new(self.step(), [0, 1])]);
        }
        Ok(vec![Kernel::new(*self, 0..n)])
    }
}
