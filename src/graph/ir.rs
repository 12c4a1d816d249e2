//! The graph IR: values (static shape, dtype, optional constant data) and nodes (an op with
//! typed attributes, input and output value ids). It knows nothing of ONNX protobufs or the GPU.

use std::collections::HashMap;
use std::sync::Arc;

use crate::error::Error;
use crate::ops;
pub use crate::ops::conv::{Epilogue, Residual};
pub use crate::ops::elementwise::{Binary, Unary};
use crate::ops::node::{Built, GraphOp, Input, NodeCx, OnnxNode};
use crate::ops::shape_math::ShapeMath;

pub use crate::tensor::{DType, Data, HostTensor};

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

/// Every op of the IR, each the op's own type from `crate::ops` (its file holds its ONNX
/// constructor, shape and dtype rule, CPU twin and kernels). This macro is the one place that
/// lists them; everything else calls the op through [`GraphOp`].
macro_rules! graph_ops {
    ($($variant:ident($ty:ty),)*) => {
        #[derive(Clone, Debug, PartialEq)]
        pub enum Op {
            $($variant($ty),)*
        }

        impl Op {
            /// The op behind the trait every stage calls.
            pub fn graph_op(&self) -> &dyn GraphOp {
                match self {
                    $(Op::$variant(o) => o,)*
                }
            }
            pub fn graph_op_mut(&mut self) -> &mut dyn GraphOp {
                match self {
                    $(Op::$variant(o) => o,)*
                }
            }
        }
    };
}

graph_ops! {
    Conv(ops::conv::ConvNode),
    ConvTranspose(ops::conv_transpose::ConvTransposeNode),
    Unary(ops::elementwise::Unary),
    Binary(ops::elementwise::Binary),
    FusedElementwise(ops::fused_elementwise::FusedElementwise),
    Variadic(ops::elementwise::Variadic),
    Concat(ops::concat::Concat),
    Split(ops::layout::Split),
    Slice(ops::layout::Slice),
    Gather(ops::layout::GatherNode),
    Transpose(ops::layout::TransposeNode),
    Expand(ops::layout::Expand),
    View(ops::view::View),
    ShapeMath(ops::shape_math::ShapeMath),
    Pool(ops::pool::PoolNode),
    BatchNorm(ops::norm::BatchNorm),
    LayerNorm(ops::norm::LayerNorm),
    MatMul(ops::matmul::MatMul),
    Gemm(ops::matmul::Gemm),
    Softmax(ops::softmax::Softmax),
    Reduce(ops::reduce::ReduceNode),
    GridSample(ops::warp::GridSample),
    Resize(ops::resize::ResizeNode),
    ArgMax(ops::argmax::ArgMax),
    Where(ops::select::Where),
    Einsum(ops::einsum::Einsum),
    CumSum(ops::cumsum::CumSumNode),
    GroupNorm(ops::group_norm::GroupNorm),
    LpNorm(ops::lp_norm::LpNorm),
    IpmWarp(ops::warp::IpmWarp),
    TableWarp(ops::warp::TableWarp),
    TokenAttention(ops::token_attention::TokenAttention),
    Pad(ops::pad::PadNode),
    Tile(ops::tile::Tile),
    DepthToSpace(ops::depth_to_space::DepthToSpace),
    Trilu(ops::trilu::Trilu),
    GatherElements(ops::gather_elements::GatherElementsNode),
    Scatter(ops::scatter::ScatterNode),
    OneHot(ops::one_hot::OneHotNode),
    TopK(ops::topk::TopKNode),
}

/// How an ONNX op type becomes an [`Op`].
type Constructor = fn(&OnnxNode) -> Built<Op>;

/// The constructor of variant `$variant` from its type's `from_onnx`.
macro_rules! built {
    ($variant:ident, $ty:path) => {
        |n| <$ty>::from_onnx(n).map(Op::$variant)
    };
}

/// The ONNX names each constructor takes: one line per op (family).
const REGISTRY: &[(&[&str], Constructor)] = &[
    (&["Conv"], built!(Conv, ops::conv::ConvNode)),
    (
        &["ConvTranspose"],
        built!(ConvTranspose, ops::conv_transpose::ConvTransposeNode),
    ),
    (
        &[
            "Relu",
            "LeakyRelu",
            "Clip",
            "Sqrt",
            "Erf",
            "Sigmoid",
            "Tanh",
            "Gelu",
            "HardSigmoid",
            "HardSwish",
            "Elu",
            "Selu",
            "Celu",
            "Softplus",
            "Softsign",
            "Mish",
            "Neg",
            "Abs",
            "Exp",
            "Log",
            "Reciprocal",
            "Floor",
            "Ceil",
            "Round",
            "Sign",
            "Sin",
            "Cos",
            "Not",
        ],
        built!(Unary, Unary),
    ),
    (
        &["Add", "Sub", "Mul", "Div", "Pow", "PRelu", "Mod"],
        built!(Binary, Binary),
    ),
    (
        &[
            "Equal",
            "Less",
            "LessOrEqual",
            "Greater",
            "GreaterOrEqual",
            "And",
            "Or",
            "Xor",
        ],
        built!(Binary, Binary),
    ),
    (&["Where"], |_| Ok(Op::Where(ops::select::Where))),
    (&["Einsum"], built!(Einsum, ops::einsum::Einsum)),
    (
        &["Sum", "Mean", "Max", "Min"],
        built!(Variadic, ops::elementwise::Variadic),
    ),
    (&["Concat"], built!(Concat, ops::concat::Concat)),
    (&["Split"], built!(Split, ops::layout::Split)),
    (&["Slice"], |_| Ok(Op::Slice(ops::layout::Slice::default()))),
    (&["Gather"], |n| {
        Ok(Op::Gather(ops::layout::GatherNode {
            axis: n.attrs.int("axis", 0),
        }))
    }),
    (&["Transpose"], |n| {
        Ok(Op::Transpose(ops::layout::TransposeNode {
            perm: n.sizes("perm"),
        }))
    }),
    (&["Expand"], |_| Ok(Op::Expand(ops::layout::Expand))),
    (
        &["Identity", "Reshape", "Flatten", "Squeeze", "Unsqueeze"],
        built!(View, ops::view::View),
    ),
    (
        &["Shape", "Cast", "CastLike", "ConstantOfShape", "Range"],
        built!(ShapeMath, ShapeMath),
    ),
    (
        &["MaxPool", "AveragePool", "GlobalAveragePool"],
        built!(Pool, ops::pool::PoolNode),
    ),
    (
        &["BatchNormalization"],
        built!(BatchNorm, ops::norm::BatchNorm),
    ),
    (
        &["LayerNormalization"],
        built!(LayerNorm, ops::norm::LayerNorm),
    ),
    (&["MatMul"], |_| {
        Ok(Op::MatMul(ops::matmul::MatMul::default()))
    }),
    (&["Gemm"], built!(Gemm, ops::matmul::Gemm)),
    (
        &["Softmax", "LogSoftmax"],
        built!(Softmax, ops::softmax::Softmax),
    ),
    (
        &[
            "ReduceMean",
            "ReduceSum",
            "ReduceSumSquare",
            "ReduceL1",
            "ReduceL2",
            "ReduceMax",
            "ReduceMin",
            "ReduceProd",
            "ReduceLogSum",
            "ReduceLogSumExp",
        ],
        built!(Reduce, ops::reduce::ReduceNode),
    ),
    (&["GridSample"], built!(GridSample, ops::warp::GridSample)),
    (&["Resize"], built!(Resize, ops::resize::ResizeNode)),
    (&["ArgMax", "ArgMin"], built!(ArgMax, ops::argmax::ArgMax)),
    (&["Pad"], built!(Pad, ops::pad::PadNode)),
    (&["Tile"], built!(Tile, ops::tile::Tile)),
    (
        &["DepthToSpace", "SpaceToDepth"],
        built!(DepthToSpace, ops::depth_to_space::DepthToSpace),
    ),
    (&["Trilu"], built!(Trilu, ops::trilu::Trilu)),
    (
        &["GatherElements"],
        built!(GatherElements, ops::gather_elements::GatherElementsNode),
    ),
    (
        &["ScatterND", "ScatterElements"],
        built!(Scatter, ops::scatter::ScatterNode),
    ),
    (&["OneHot"], built!(OneHot, ops::one_hot::OneHotNode)),
    (&["TopK"], built!(TopK, ops::topk::TopKNode)),
    (&["CumSum"], built!(CumSum, ops::cumsum::CumSumNode)),
    (
        &["InstanceNormalization", "GroupNormalization"],
        built!(GroupNorm, ops::group_norm::GroupNorm),
    ),
    (&["LpNormalization"], built!(LpNorm, ops::lp_norm::LpNorm)),
];

impl Op {
    /// The op for an ONNX node of the default domain; None when the op type is not supported.
    pub fn from_onnx(n: &OnnxNode) -> Option<Built<Op>> {
        REGISTRY
            .iter()
            .find(|(names, _)| names.contains(&n.op_type))
            .map(|(_, make)| make(n))
    }

    /// Every ONNX op type the importer maps.
    pub fn onnx_names() -> impl Iterator<Item = &'static str> {
        REGISTRY.iter().flat_map(|(names, _)| names.iter().copied())
    }

    /// The ONNX op type (or the fused op's name) for errors and profiles.
    pub fn kind(&self) -> &'static str {
        self.graph_op().kind()
    }

    /// Ops that only move or relabel data: on the GPU they are views of their input's buffer.
    pub fn is_view(&self) -> bool {
        self.graph_op().is_view()
    }

    /// Ops this runtime evaluates only when every input is constant (shape arithmetic).
    pub fn const_only(&self) -> bool {
        self.graph_op().const_only()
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

    /// Node `idx` as its op sees it (input shapes, dtypes and constants; output shapes).
    pub fn node_cx(&self, idx: usize) -> NodeCx<'_> {
        let node = &self.nodes[idx];
        NodeCx {
            name: &node.name,
            kind: node.op.kind(),
            inputs: node
                .inputs
                .iter()
                .map(|i| {
                    i.map(|v| {
                        let v = &self.values[v];
                        Input {
                            name: &v.name,
                            shape: &v.shape,
                            dtype: v.dtype,
                            konst: v.konst.as_deref(),
                        }
                    })
                })
                .collect(),
            outputs: node
                .outputs
                .iter()
                .map(|&o| (self.values[o].shape.as_slice(), self.values[o].dtype))
                .collect(),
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
