//! A fused chain of elementwise ops: one kernel evaluating a small expression program over up to
//! [`MAX_INPUTS`] inputs (numpy broadcasting, any input may broadcast: [N, C, 1, 1] scales,
//! scalars, full tensors). The program is a list of steps, each a [`Unary`] or [`Binary`] of the
//! chain's vocabulary over inputs, earlier steps or constants; the last step is the output.
//!
//! The WGSL kernel is generated from the program (`wgsl`): one line per step calling the shared
//! scalar functions of `common/unary_fns.wgsl` / `common/binary_fns.wgsl` with literal op codes
//! (so each call folds to its one case) and constants as exact bit patterns; inputs of the output's
//! own shape are read at the element's index, scalars at 0, the others through per-axis strides
//! decoded once per run of `RUN` elements along the last axis. One shader (and pipeline) per
//! distinct program and input layout, named by a hash of both, made on first use (plan build);
//! the CPU twin evaluates the same steps (tests, constant folding). The graph rule that builds
//! these nodes is `graph::passes::fuse_elementwise`.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::sync::{Mutex, OnceLock};

use crate::error::{Error, Result};
use crate::gpu::{Context, Shader};
use crate::ops::elementwise::{
    broadcast_offsets, broadcast_shape, broadcast_strides, Binary, Unary,
};
use crate::ops::layout::{check_rank, ranked, MAX_RANK};
use crate::ops::node::{GraphOp, Kernel, NodeCx, Outputs};
use crate::ops::{dispatch_grid, last_axis_run, non_empty, Op, Prepared, Tensors};
use crate::tensor::{numel, DType, HostTensor, Tensor};

/// Inputs a fused kernel binds (with the output and the uniform: 8 bindings, within every
/// adapter's per-stage storage-buffer limit).
pub const MAX_INPUTS: usize = 6;
/// Steps a program may have (keeps generated shaders small).
pub const MAX_STEPS: usize = 48;

/// What a step reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Operand {
    /// The node's input k.
    Input(usize),
    /// The result of an earlier step.
    Step(usize),
    Const(f32),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    Unary(Unary, Operand),
    Binary(Binary, Operand, Operand),
}

/// The program: `inputs` node inputs, `steps` in order, the last one the result.
#[derive(Clone, Debug, PartialEq)]
pub struct FusedElementwise {
    pub inputs: usize,
    pub steps: Vec<Step>,
}

impl FusedElementwise {
    /// The scalar program at one element, `x[k]` the value of input k there.
    pub fn eval(&self, x: &[f32]) -> f32 {
        self.eval_with(x, &mut Vec::with_capacity(self.steps.len()))
    }

    /// `eval` with the step results in `s` (cleared first; reused across elements).
    fn eval_with(&self, x: &[f32], s: &mut Vec<f32>) -> f32 {
        s.clear();
        let get = |s: &[f32], o: Operand| match o {
            Operand::Input(k) => x[k],
            Operand::Step(k) => s[k],
            Operand::Const(c) => c,
        };
        for st in &self.steps {
            let v = match *st {
                Step::Unary(u, a) => u.apply(get(s, a)),
                Step::Binary(b, a, c) => b.apply(get(s, a), get(s, c)),
            };
            s.push(v);
        }
        s.last().copied().unwrap_or(0.0)
    }

    /// The ops of the program, in order, for labels and reports: `Sigmoid*Mul`.
    pub fn summary(&self) -> String {
        let names: Vec<&str> = self
            .steps
            .iter()
            .map(|s| match s {
                Step::Unary(u, _) => u.kind(),
                Step::Binary(b, _, _) => b.kind(),
            })
            .collect();
        names.join("*")
    }

    /// Checks the program reads only inputs it has and earlier steps.
    fn check(&self) -> Result<()> {
        let ok = |o: &Operand, i: usize| match *o {
            Operand::Input(k) => k < self.inputs,
            Operand::Step(k) => k < i,
            Operand::Const(_) => true,
        };
        let valid = !self.steps.is_empty()
            && self.steps.len() <= MAX_STEPS
            && self.inputs <= MAX_INPUTS
            && self.steps.iter().enumerate().all(|(i, s)| match s {
                Step::Unary(_, a) => ok(a, i),
                Step::Binary(_, a, b) => ok(a, i) && ok(b, i),
            });
        if valid {
            Ok(())
        } else {
            Err(Error::invalid(
                "FusedElementwise",
                format!("malformed program {self:?}"),
            ))
        }
    }

    /// The output shape of the inputs' shapes.
    fn out_shape(&self, inputs: &[&[usize]]) -> Result<Vec<usize>> {
        let mut out = inputs[0].to_vec();
        for s in &inputs[1..] {
            out = broadcast_shape("FusedElementwise", &out, s)?;
        }
        Ok(out)
    }

    /// The composed shader of this program with inputs laid out as `modes`, made once.
    fn shader(&self, modes: &[Mode]) -> Shader {
        let key = format!("{:?} {modes:?}", self.steps);
        let name = shader_name(&key);
        Shader::composed(name, || wgsl(self, modes), crate::ops::wgsl_parts)
    }
}

/// How the kernel indexes one input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// The output's own shape: the element's index.
    Full,
    /// One element: index 0.
    Scalar,
    /// Broadcast: per-axis strides.
    Strided,
}

/// A stable shader name per distinct program and layout (FNV-1a of the key), each name made
/// `'static` once; two keys hashing alike get distinct suffixes.
fn shader_name(key: &str) -> &'static str {
    static NAMES: OnceLock<Mutex<HashMap<String, &'static str>>> = OnceLock::new();
    let mut map = NAMES
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    if let Some(n) = map.get(key) {
        return n;
    }
    let h = key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    });
    let mut name = format!("fused_elementwise_{h:016x}");
    while map.values().any(|n| *n == name) {
        name.push('x');
    }
    let name: &'static str = Box::leak(name.into_boxed_str());
    map.insert(key.to_string(), name);
    name
}

/// An exact f32 literal (infinities and NaN included), its value in a comment.
fn lit(v: f32) -> String {
    format!("bitcast<f32>({:#010x}u) /* {v:e} */", v.to_bits())
}

/// The generated kernel: input k is binding k, the output binding `inputs`, the uniform next.
pub fn wgsl(f: &FusedElementwise, modes: &[Mode]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "// Generated by ops/fused_elementwise.rs: {}",
        f.summary()
    );
    s.push_str("#include \"common/unary_fns.wgsl\"\n#include \"common/binary_fns.wgsl\"\n");
    s.push_str("#include \"FusedParams\"\n\noverride RUN: u32 = 1u;\n\n");
    for k in 0..f.inputs {
        let _ = writeln!(
            s,
            "@group(0) @binding({k}) var<storage, read> x{k}: array<f32>;"
        );
    }
    let n = f.inputs;
    let _ = writeln!(
        s,
        "@group(0) @binding({n}) var<storage, read_write> y: array<f32>;\n\
         @group(0) @binding({}) var<uniform> p: FusedParams;\n",
        n + 1
    );
    s.push_str(
        "// Input k's stride along axis d.\n\
         fn stride(k: u32, d: u32) -> u32 {\n    let s = k * 8u + d;\n    \
         return p.strides[s / 4u][s % 4u];\n}\n\n",
    );
    s.push_str("fn element(inv: u32) {\n    let i = inv * RUN;\n");
    let strided: Vec<usize> = (0..n).filter(|&k| modes[k] == Mode::Strided).collect();
    if !strided.is_empty() {
        for k in &strided {
            let _ = writeln!(s, "    var o{k} = 0u;");
        }
        s.push_str(
            "    var rem = i;\n    for (var d = i32(p.rank) - 1; d >= 0; d = d - 1) {\n        \
             let du = u32(d);\n        let dim = p.shape[du / 4u][du % 4u];\n        \
             let c = rem % dim;\n        rem = rem / dim;\n",
        );
        for k in &strided {
            let _ = writeln!(s, "        o{k} = o{k} + c * stride({k}u, du);");
        }
        s.push_str("    }\n    let last = p.rank - 1u;\n");
        for k in &strided {
            let _ = writeln!(s, "    let l{k} = stride({k}u, last);");
        }
    }
    s.push_str("    for (var j = 0u; j < RUN; j++) {\n");
    for k in 0..n {
        let idx = match modes[k] {
            Mode::Full => "i + j".to_string(),
            Mode::Scalar => "0u".to_string(),
            Mode::Strided => format!("o{k} + j * l{k}"),
        };
        let _ = writeln!(s, "        let a{k} = x{k}[{idx}];");
    }
    let op = |o: Operand| match o {
        Operand::Input(k) => format!("a{k}"),
        Operand::Step(k) => format!("s{k}"),
        Operand::Const(c) => lit(c),
    };
    for (i, st) in f.steps.iter().enumerate() {
        let e = match *st {
            Step::Unary(u, a) => {
                let (code, alpha, beta) = u.code();
                format!(
                    "unary_fn({code}u, {}, {}, {})",
                    op(a),
                    lit(alpha),
                    lit(beta)
                )
            }
            Step::Binary(b, a, c) => format!("binary_fn({}u, {}, {})", b.code(), op(a), op(c)),
        };
        let _ = writeln!(s, "        let s{i} = {e};");
    }
    let _ = writeln!(
        s,
        "        y[i + j] = s{};\n    }}\n}}\n",
        f.steps.len() - 1
    );
    s.push_str("#include \"common/elements.wgsl\"\n");
    s
}

/// Strides of the inputs, MAX_RANK slots each, 4 to a vec4.
const STRIDE_VEC4S: usize = MAX_RANK * MAX_INPUTS / 4;

crate::wgsl_struct! {
    pub(crate) struct FusedParams {
        n: u32,
        rank: u32,
        _pad: [u32; 2],
        shape: [u32; MAX_RANK],
        strides: [[u32; 4]; STRIDE_VEC4S],
    }
}

/// A representative program (SiLU times a broadcast scale), for the shader tests.
pub(crate) fn example_shader() -> Shader {
    let f = FusedElementwise {
        inputs: 3,
        steps: vec![
            Step::Unary(Unary::Silu, Operand::Input(0)),
            Step::Binary(Binary::Mul, Operand::Step(0), Operand::Input(1)),
            Step::Binary(Binary::Add, Operand::Step(1), Operand::Input(2)),
            Step::Unary(
                Unary::Clip {
                    min: f32::NEG_INFINITY,
                    max: 6.0,
                },
                Operand::Step(2),
            ),
        ],
    };
    f.shader(&[Mode::Full, Mode::Strided, Mode::Scalar])
}

impl Op for FusedElementwise {
    crate::op_name!("FusedElementwise");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        self.check()?;
        if inputs.len() != self.inputs || inputs.is_empty() {
            return Err(Error::invalid(
                "FusedElementwise",
                format!("expected {} inputs, got {}", self.inputs, inputs.len()),
            ));
        }
        for s in inputs {
            non_empty("FusedElementwise", "x", s)?;
        }
        let out = self.out_shape(inputs)?;
        check_rank("FusedElementwise", "x", &out)?;
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape.as_slice()).collect();
        let out = self.output_shapes(&shapes)?.remove(0);
        crate::ops::check_output("FusedElementwise", outputs, &out)?;
        let modes: Vec<Mode> = shapes
            .iter()
            .map(|s| match s {
                s if *s == out.as_slice() => Mode::Full,
                s if numel(s) == 1 => Mode::Scalar,
                _ => Mode::Strided,
            })
            .collect();
        let mut strides = [[0u32; 4]; STRIDE_VEC4S];
        for (k, s) in shapes.iter().enumerate() {
            for (d, st) in broadcast_strides(s, &out).into_iter().enumerate() {
                let at = k * MAX_RANK + d;
                strides[at / 4][at % 4] = st as u32;
            }
        }
        let run = last_axis_run(&out);
        let params = FusedParams {
            n: (numel(&out) / run) as u32,
            rank: out.len().max(1) as u32,
            _pad: [0; 2],
            shape: ranked(out.iter().map(|&d| d as u32), 1),
            strides,
        };
        let p = ctx.pipeline(&self.shader(&modes), "main", &[("RUN", run as f64)])?;
        let mut buffers: Vec<_> = inputs.to_vec();
        buffers.push(outputs[0]);
        dispatch_grid(
            ctx,
            format!("Fused[{}]", self.summary()),
            &p,
            &buffers,
            &params,
            params.n.div_ceil(256),
        )
        .map(Prepared::one)
    }
    crate::divides_elementwise!();
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape.as_slice()).collect();
        let out = self.output_shapes(&shapes)?.remove(0);
        let data = self.eval_all(&out, &shapes, |k, i| inputs[k].data[i]);
        Ok(vec![Tensor { shape: out, data }])
    }
}

impl FusedElementwise {
    /// The program at every element of `out`, input k's element i read by `x(k, i)`.
    fn eval_all(
        &self,
        out: &[usize],
        shapes: &[&[usize]],
        x: impl Fn(usize, usize) -> f32,
    ) -> Vec<f32> {
        let idx = broadcast_offsets(out, shapes);
        let mut vals = vec![0.0; self.inputs];
        let mut steps = Vec::with_capacity(self.steps.len());
        (0..numel(out))
            .map(|e| {
                for (k, v) in vals.iter_mut().enumerate() {
                    *v = x(k, idx[k][e]);
                }
                self.eval_with(&vals, &mut steps)
            })
            .collect()
    }
}

impl GraphOp for FusedElementwise {
    crate::node_kind!("FusedElementwise");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        self.check().map_err(|e| cx.err(e.to_string()))?;
        if cx.inputs.len() != self.inputs {
            return Err(cx.err(format!(
                "{} inputs for a program of {}",
                cx.inputs.len(),
                self.inputs
            )));
        }
        let mut out = cx.shape(0)?.to_vec();
        for i in 0..self.inputs {
            let x = cx.input(i)?;
            if x.dtype != DType::F32 {
                return Err(cx.err(format!("input `{}` is not float32", x.name)));
            }
            out = cx.broadcast(&out, x.shape)?;
        }
        Ok(vec![(out, DType::F32)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(ins) = (0..self.inputs)
            .map(|i| cx.konst(i).map(|t| t.as_f32()))
            .collect::<Option<Vec<_>>>()
        else {
            return Ok(None);
        };
        let shapes: Vec<&[usize]> = (0..self.inputs)
            .map(|i| cx.shape(i))
            .collect::<Result<_>>()?;
        let out = cx.out_shape(0).to_vec();
        let data = self.eval_all(&out, &shapes, |k, i| ins[k][i]);
        Ok(Some(vec![HostTensor::f32(out, data)]))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(self.clone(), 0..self.inputs)])
    }
}
