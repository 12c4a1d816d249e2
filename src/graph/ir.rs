//! The graph IR: values (static shape, dtype, optional constant data) and nodes (an op with
//! typed attributes, input and output value ids). It knows nothing of ONNX protobufs or the GPU.

use std::collections::HashMap;
use std::sync::Arc;

use crate::error::{Error, Result};

/// Element type of an IR value. f32 is the compute type; i64 carries shapes, indices and axes
/// (folded on the CPU) and the indices ArgMax produces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    F32,
    I64,
}

impl DType {
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "float32",
            DType::I64 => "int64",
        }
    }
}

/// Host data of a constant or an I/O tensor.
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

impl Data {
    pub fn len(&self) -> usize {
        match self {
            Data::F32(v) => v.len(),
            Data::I64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn dtype(&self) -> DType {
        match self {
            Data::F32(_) => DType::F32,
            Data::I64(_) => DType::I64,
        }
    }
}

/// A host tensor of either dtype: constants, graph inputs and outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Data,
}

impl HostTensor {
    pub fn f32(shape: Vec<usize>, v: Vec<f32>) -> HostTensor {
        HostTensor {
            shape,
            data: Data::F32(v),
        }
    }
    pub fn i64(shape: Vec<usize>, v: Vec<i64>) -> HostTensor {
        HostTensor {
            shape,
            data: Data::I64(v),
        }
    }
    pub fn dtype(&self) -> DType {
        self.data.dtype()
    }
    pub fn numel(&self) -> usize {
        self.data.len()
    }
    /// Values as i64 (f32 truncated), for attribute-like inputs.
    pub fn as_i64(&self) -> Vec<i64> {
        match &self.data {
            Data::I64(v) => v.clone(),
            Data::F32(v) => v.iter().map(|&x| x as i64).collect(),
        }
    }
    /// Values as f32 (i64 converted), e.g. for indices read back as floats.
    pub fn as_f32(&self) -> Vec<f32> {
        match &self.data {
            Data::F32(v) => v.clone(),
            Data::I64(v) => v.iter().map(|&x| x as f32).collect(),
        }
    }
    pub fn to_tensor(&self) -> crate::tensor::Tensor {
        crate::tensor::Tensor {
            shape: self.shape.clone(),
            data: self.as_f32(),
        }
    }
}

impl From<crate::tensor::Tensor> for HostTensor {
    fn from(t: crate::tensor::Tensor) -> HostTensor {
        HostTensor {
            shape: t.shape,
            data: Data::F32(t.data),
        }
    }
}

pub type ValueId = usize;

#[derive(Clone, Debug)]
pub struct Value {
    pub name: String,
    /// Static shape; empty until shape inference reached the value (scalars are `[]` too, see
    /// `known`).
    pub shape: Vec<usize>,
    pub known: bool,
    pub dtype: DType,
    /// Constant data (initializers, Constant nodes, folded results).
    pub konst: Option<Arc<HostTensor>>,
}

/// ONNX `auto_pad`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutoPad {
    NotSet,
    SameUpper,
    SameLower,
    Valid,
}

/// Attributes shared by Conv, ConvTranspose and the pools (spatial ops).
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    pub kernel_shape: Vec<usize>,
    pub strides: Vec<usize>,
    /// ONNX order: all begins, then all ends.
    pub pads: Vec<usize>,
    pub dilations: Vec<usize>,
    pub auto_pad: AutoPad,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Unary {
    Relu,
    LeakyRelu(f32),
    Clip(f32, f32),
    Sqrt,
    Erf,
    Gelu { tanh: bool },
    Sigmoid,
    Tanh,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResizeMode {
    Nearest,
    Linear,
    Cubic,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoordMode {
    HalfPixel,
    HalfPixelSymmetric,
    PytorchHalfPixel,
    AlignCorners,
    Asymmetric,
    TfCropAndResize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NearestMode {
    RoundPreferFloor,
    RoundPreferCeil,
    Floor,
    Ceil,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ResizeAttrs {
    pub mode: ResizeMode,
    pub coord: CoordMode,
    pub nearest: NearestMode,
    pub exclude_outside: bool,
    pub cubic_coeff_a: f32,
    pub extrapolation_value: f32,
    pub antialias: bool,
    pub axes: Option<Vec<i64>>,
    pub keep_aspect_ratio_policy: String,
    /// Per-dimension scale, filled by shape inference from `scales` or `sizes`.
    pub scales: Vec<f32>,
    pub roi: Vec<f32>,
}

/// What a fused Conv does after the convolution (and bias).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Epilogue {
    /// Relu, LeakyRelu or Clip (the ones the conv kernels fuse).
    pub act: Option<Unary>,
    /// Input 3 (after X, W, B, where B may be omitted) is added; `Some(true)`: before the
    /// activation (Conv -> Add -> Relu), `Some(false)`: after it (Conv -> Relu -> Add).
    pub residual: Option<bool>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    Conv {
        w: Window,
        group: usize,
        epi: Epilogue,
    },
    ConvTranspose {
        w: Window,
        group: usize,
        output_padding: Vec<usize>,
        output_shape: Vec<usize>,
    },
    Unary(Unary),
    Binary(Binary),
    Concat {
        axis: i64,
    },
    /// `split` sizes come from the attribute (opset < 13), the second input or an even split.
    Split {
        axis: i64,
        split: Vec<usize>,
        num_outputs: usize,
    },
    /// starts/ends/axes/steps from inputs 1..4 (constant) after shape inference.
    Slice {
        starts: Vec<i64>,
        ends: Vec<i64>,
        axes: Vec<i64>,
        steps: Vec<i64>,
    },
    Gather {
        axis: i64,
    },
    Shape {
        start: i64,
        end: Option<i64>,
    },
    Identity,
    Reshape {
        allowzero: bool,
    },
    Transpose {
        perm: Vec<usize>,
    },
    Flatten {
        axis: i64,
    },
    Squeeze {
        axes: Option<Vec<i64>>,
    },
    Unsqueeze {
        axes: Option<Vec<i64>>,
    },
    Expand,
    MaxPool {
        w: Window,
        ceil_mode: bool,
        storage_order: i64,
    },
    AveragePool {
        w: Window,
        ceil_mode: bool,
        count_include_pad: bool,
    },
    GlobalAveragePool,
    BatchNorm {
        epsilon: f32,
    },
    MatMul,
    Gemm {
        alpha: f32,
        beta: f32,
        trans_a: bool,
        trans_b: bool,
    },
    /// `legacy`: opset < 13 semantics (the dims from `axis` on are flattened into one).
    Softmax {
        axis: i64,
        legacy: bool,
    },
    LayerNorm {
        axis: i64,
        epsilon: f32,
    },
    ReduceMean {
        axes: Option<Vec<i64>>,
        keepdims: bool,
        noop_with_empty_axes: bool,
    },
    /// mode: 0 bilinear, 1 nearest, 2 bicubic.
    GridSample {
        mode: u8,
        padding: GridPadding,
        align_corners: bool,
    },
    Resize(Box<ResizeAttrs>),
    ArgMax {
        axis: i64,
        keepdims: bool,
        select_last_index: bool,
    },
    /// Constant-only helpers torch export emits around shapes; always folded on the CPU.
    Cast {
        to: DType,
    },
    ConstantOfShape {
        value: HostTensor,
    },
    Equal,
    Where,
    Range,
    /// Fused by `passes::fuse`: GridSample of `x` with a grid computed from a per-camera 3x3
    /// homography (input 1, shape (N, 3, 3), normalized output -> normalized input).
    IpmWarp {
        out_h: usize,
        out_w: usize,
        nearest: bool,
    },
    /// Fused by `passes::fuse`: multi-head attention over token rows. Inputs q, k, v
    /// [n, t, heads * d] (head `h` owns channels h d .. (h + 1) d); output
    /// [n, t, heads * d] = per (n, head): softmax(q k^T * scale) v.
    TokenAttention {
        heads: usize,
        scale: f32,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GridPadding {
    Zeros,
    Border,
    Reflection,
}

impl Op {
    /// The ONNX op type (or the fused op's name) for errors and profiles.
    pub fn kind(&self) -> &'static str {
        match self {
            Op::Conv { epi, .. } => match (epi.residual, epi.act.is_some()) {
                (None, false) => "Conv",
                (None, true) => "Conv+Act",
                (Some(_), false) => "Conv+Add",
                (Some(true), true) => "Conv+Add+Act",
                (Some(false), true) => "Conv+Act+Add",
            },
            Op::ConvTranspose { .. } => "ConvTranspose",
            Op::Unary(u) => match u {
                Unary::Relu => "Relu",
                Unary::LeakyRelu(_) => "LeakyRelu",
                Unary::Clip(..) => "Clip",
                Unary::Sqrt => "Sqrt",
                Unary::Erf => "Erf",
                Unary::Gelu { .. } => "Gelu",
                Unary::Sigmoid => "Sigmoid",
                Unary::Tanh => "Tanh",
            },
            Op::Binary(b) => match b {
                Binary::Add => "Add",
                Binary::Sub => "Sub",
                Binary::Mul => "Mul",
                Binary::Div => "Div",
                Binary::Pow => "Pow",
            },
            Op::Concat { .. } => "Concat",
            Op::Split { .. } => "Split",
            Op::Slice { .. } => "Slice",
            Op::Gather { .. } => "Gather",
            Op::Shape { .. } => "Shape",
            Op::Identity => "Identity",
            Op::Reshape { .. } => "Reshape",
            Op::Transpose { .. } => "Transpose",
            Op::Flatten { .. } => "Flatten",
            Op::Squeeze { .. } => "Squeeze",
            Op::Unsqueeze { .. } => "Unsqueeze",
            Op::Expand => "Expand",
            Op::MaxPool { .. } => "MaxPool",
            Op::AveragePool { .. } => "AveragePool",
            Op::GlobalAveragePool => "GlobalAveragePool",
            Op::BatchNorm { .. } => "BatchNormalization",
            Op::MatMul => "MatMul",
            Op::Gemm { .. } => "Gemm",
            Op::Softmax { .. } => "Softmax",
            Op::LayerNorm { .. } => "LayerNormalization",
            Op::ReduceMean { .. } => "ReduceMean",
            Op::GridSample { .. } => "GridSample",
            Op::Resize(_) => "Resize",
            Op::ArgMax { .. } => "ArgMax",
            Op::Cast { .. } => "Cast",
            Op::ConstantOfShape { .. } => "ConstantOfShape",
            Op::Equal => "Equal",
            Op::Where => "Where",
            Op::Range => "Range",
            Op::IpmWarp { .. } => "IpmWarp",
            Op::TokenAttention { .. } => "TokenAttention",
        }
    }

    /// Ops that only move or relabel data: on the GPU they are views of their input's buffer.
    pub fn is_view(&self) -> bool {
        matches!(
            self,
            Op::Identity
                | Op::Reshape { .. }
                | Op::Flatten { .. }
                | Op::Squeeze { .. }
                | Op::Unsqueeze { .. }
        )
    }

    /// Ops this runtime evaluates only when every input is constant (shape arithmetic).
    pub fn const_only(&self) -> bool {
        matches!(
            self,
            Op::Shape { .. }
                | Op::Cast { .. }
                | Op::ConstantOfShape { .. }
                | Op::Equal
                | Op::Where
                | Op::Range
        )
    }
}

#[derive(Clone, Debug)]
pub struct Node {
    pub name: String,
    pub op: Op,
    /// `None` for an omitted optional input (empty name in ONNX).
    pub inputs: Vec<Option<ValueId>>,
    pub outputs: Vec<ValueId>,
}

impl Node {
    pub fn input(&self, i: usize) -> Option<ValueId> {
        self.inputs.get(i).copied().flatten()
    }
    pub fn err(&self, msg: impl Into<String>) -> Error {
        Error::onnx(&self.name, self.op.kind(), msg)
    }
}

/// A graph in topological order.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    pub values: Vec<Value>,
    pub nodes: Vec<Node>,
    pub inputs: Vec<ValueId>,
    pub outputs: Vec<ValueId>,
    /// Public names of the outputs (a rewrite may point an output at another value).
    pub output_names: Vec<String>,
}

impl Graph {
    pub fn add_value(&mut self, name: impl Into<String>, dtype: DType) -> ValueId {
        self.values.push(Value {
            name: name.into(),
            shape: Vec::new(),
            known: false,
            dtype,
            konst: None,
        });
        self.values.len() - 1
    }

    pub fn add_const(&mut self, name: impl Into<String>, t: HostTensor) -> ValueId {
        let id = self.add_value(name, t.dtype());
        self.set_const(id, t);
        id
    }

    pub fn set_const(&mut self, id: ValueId, t: HostTensor) {
        let v = &mut self.values[id];
        v.shape = t.shape.clone();
        v.known = true;
        v.dtype = t.dtype();
        v.konst = Some(Arc::new(t));
    }

    pub fn konst(&self, id: ValueId) -> Option<&HostTensor> {
        self.values[id].konst.as_deref()
    }

    pub fn shape(&self, id: ValueId) -> &[usize] {
        &self.values[id].shape
    }

    /// Number of nodes reading each value (graph outputs count as one reader).
    pub fn use_counts(&self) -> Vec<usize> {
        let mut n = vec![0; self.values.len()];
        for node in &self.nodes {
            for i in node.inputs.iter().flatten() {
                n[*i] += 1;
            }
        }
        for &o in &self.outputs {
            n[o] += 1;
        }
        n
    }

    /// The node producing each value, if any.
    pub fn producers(&self) -> HashMap<ValueId, usize> {
        let mut m = HashMap::new();
        for (i, node) in self.nodes.iter().enumerate() {
            for &o in &node.outputs {
                m.insert(o, i);
            }
        }
        m
    }

    /// Replaces every use of `old` by `new` (node inputs and graph outputs keep their names:
    /// a graph output that becomes another value is renamed to keep the public name).
    pub fn replace_uses(&mut self, old: ValueId, new: ValueId) {
        for node in &mut self.nodes {
            for i in node.inputs.iter_mut().flatten() {
                if *i == old {
                    *i = new;
                }
            }
        }
        for o in &mut self.outputs {
            if *o == old {
                *o = new;
            }
        }
    }

    /// Count of nodes by op kind, for reports.
    pub fn op_histogram(&self) -> Vec<(String, usize)> {
        let mut m: HashMap<&str, usize> = HashMap::new();
        for n in &self.nodes {
            *m.entry(n.op.kind()).or_default() += 1;
        }
        let mut v: Vec<(String, usize)> = m.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        v.sort();
        v
    }
}

/// Resolves a possibly negative axis against a rank, naming the node on error.
pub fn norm_axis(node: &Node, axis: i64, rank: usize) -> Result<usize> {
    let r = rank as i64;
    let a = if axis < 0 { axis + r } else { axis };
    if a < 0 || a >= r.max(1) {
        return Err(node.err(format!(
            "axis {axis} is out of range for a rank-{rank} tensor"
        )));
    }
    Ok(a as usize)
}
