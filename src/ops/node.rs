//! The graph side of an op: every op of the IR implements [`GraphOp`] in its own file, next to
//! its kernels. The op is built from the ONNX attributes ([`OnnxNode`]), states its output shapes
//! and dtypes (reading constant inputs where they decide a shape), evaluates itself on constant
//! inputs (constant folding: its CPU twin) and lowers itself to the GPU ops that compute it.
//! The graph layer drives ops only through this trait; it sees a node through a [`NodeCx`]
//! (inputs' shapes, dtypes, constants), so this layer knows nothing of the graph.

use std::cell::RefCell;

use crate::error::{Error, Result};
use crate::ops::Op as GpuOp;
use crate::tensor::{DType, Data, HostTensor};

/// What an op sees of one input of its node.
#[derive(Clone, Copy, Debug)]
pub struct Input<'a> {
    pub name: &'a str,
    pub shape: &'a [usize],
    pub dtype: DType,
    pub konst: Option<&'a HostTensor>,
}

/// A node as its op sees it.
pub struct NodeCx<'a> {
    pub name: &'a str,
    pub kind: &'a str,
    /// `None` for an omitted optional input.
    pub inputs: Vec<Option<Input<'a>>>,
    /// Output shapes and dtypes (known once `infer` ran); the count is the node's wiring.
    pub outputs: Vec<(&'a [usize], DType)>,
}

impl<'a> NodeCx<'a> {
    pub fn err(&self, msg: impl Into<String>) -> Error {
        Error::onnx(self.name, self.kind, msg)
    }
    /// Input `i` when the node has it.
    pub fn opt(&self, i: usize) -> Option<&Input<'a>> {
        self.inputs.get(i).and_then(|x| x.as_ref())
    }
    pub fn has(&self, i: usize) -> bool {
        self.opt(i).is_some()
    }
    /// Input `i`, required.
    pub fn input(&self, i: usize) -> Result<&Input<'a>> {
        self.opt(i)
            .ok_or_else(|| self.err(format!("input {i} is required")))
    }
    pub fn shape(&self, i: usize) -> Result<&'a [usize]> {
        Ok(self.input(i)?.shape)
    }
    /// Input `i`'s constant value, when it has one.
    pub fn konst(&self, i: usize) -> Option<&'a HostTensor> {
        self.opt(i).and_then(|x| x.konst)
    }
    pub fn is_const(&self, i: usize) -> bool {
        self.konst(i).is_some()
    }
    /// The constant values of input `i` as integers; None when the input is omitted; an error
    /// naming it when it is computed at run time.
    pub fn const_ints(&self, i: usize, what: &str) -> Result<Option<Vec<i64>>> {
        self.const_input(i, what, HostTensor::as_i64)
    }
    pub fn const_floats(&self, i: usize, what: &str) -> Result<Option<Vec<f32>>> {
        self.const_input(i, what, HostTensor::as_f32)
    }
    fn const_input<T>(
        &self,
        i: usize,
        what: &str,
        read: fn(&HostTensor) -> T,
    ) -> Result<Option<T>> {
        let Some(x) = self.opt(i) else {
            return Ok(None);
        };
        match x.konst {
            Some(t) => Ok(Some(read(t))),
            None => Err(self.err(format!(
                "input {i} ({what}, `{}`) is computed at run time; this runtime needs it constant",
                x.name
            ))),
        }
    }
    /// The constant integers of input `i`, which the node needs (`what` names it in the error).
    pub fn required_ints(&self, i: usize, what: &str) -> Result<Vec<i64>> {
        self.const_ints(i, what)?
            .ok_or_else(|| self.err(format!("input {i} ({what}) is required")))
    }
    /// The constant floats of input `i`, which the node needs.
    pub fn required_floats(&self, i: usize, what: &str) -> Result<Vec<f32>> {
        self.const_floats(i, what)?
            .ok_or_else(|| self.err(format!("input {i} ({what}) is required")))
    }
    /// `GraphOp::fold` of a node with one output made from its input 0: `data(x)` in the shape
    /// `infer` gave, when x is constant (else None).
    pub fn fold_one(
        &self,
        data: impl FnOnce(&'a HostTensor) -> Result<Data>,
    ) -> Result<Option<Vec<HostTensor>>> {
        let Some(x) = self.konst(0) else {
            return Ok(None);
        };
        self.folded(data(x)?)
    }
    /// What `GraphOp::fold` hands back for a node with one output: `data` in the shape `infer`
    /// gave.
    pub fn folded(&self, data: Data) -> Result<Option<Vec<HostTensor>>> {
        Ok(Some(vec![HostTensor {
            shape: self.out_shape(0).to_vec(),
            data,
        }]))
    }
    pub fn out_shape(&self, k: usize) -> &'a [usize] {
        self.outputs.get(k).map(|o| o.0).unwrap_or(&[])
    }
    pub fn out_dtype(&self, k: usize) -> DType {
        self.outputs.get(k).map(|o| o.1).unwrap_or(DType::F32)
    }
    /// Resolves a possibly negative axis against a rank.
    pub fn axis(&self, axis: i64, rank: usize) -> Result<usize> {
        let r = rank as i64;
        let a = if axis < 0 { axis + r } else { axis };
        if a < 0 || a >= r.max(1) {
            return Err(self.err(format!(
                "axis {axis} is out of range for a rank-{rank} tensor"
            )));
        }
        Ok(a as usize)
    }
    /// Normalizes a list of axes against `rank` (negative allowed), rejecting duplicates.
    pub fn axes(&self, axes: &[i64], rank: usize) -> Result<Vec<usize>> {
        let mut out = Vec::new();
        for &a in axes {
            let x = self.axis(a, rank)?;
            if out.contains(&x) {
                return Err(self.err(format!("axis {a} is repeated")));
            }
            out.push(x);
        }
        Ok(out)
    }
    /// Numpy broadcasting of two shapes.
    pub fn broadcast(&self, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
        broadcast(a, b).ok_or_else(|| self.err(format!("shapes {a:?} and {b:?} do not broadcast")))
    }
}

/// The `GraphOp` items that only state facts about a node: `node_kind!("Tile", host: 1)` is its
/// `kind` and the inputs it reads on the host (`host_inputs`).
#[macro_export]
macro_rules! node_kind {
    ($kind:expr) => {
        fn kind(&self) -> &'static str {
            $kind
        }
    };
    ($kind:expr, host: $($i:expr),+) => {
        $crate::node_kind!($kind);
        fn host_inputs(&self) -> &'static [usize] {
            &[$($i),+]
        }
    };
}

/// `Op::name` of an op with one name: `op_name!("Pad")`.
#[macro_export]
macro_rules! op_name {
    ($name:expr) => {
        fn name(&self) -> &str {
            $name
        }
    };
}

/// Numpy broadcasting of two shapes; None when they do not broadcast.
pub fn broadcast(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let r = a.len().max(b.len());
    let dim = |s: &[usize], i: usize| {
        if i + s.len() >= r {
            s[i + s.len() - r]
        } else {
            1
        }
    };
    (0..r)
        .map(|i| match (dim(a, i), dim(b, i)) {
            (x, y) if x == y => Some(x),
            (1, y) => Some(y),
            (x, 1) => Some(x),
            _ => None,
        })
        .collect()
}

/// Output shapes and dtypes of a node, in output order.
pub type Outputs = Vec<(Vec<usize>, DType)>;

/// One GPU op of a lowered node: reads node inputs by index (each optionally viewed with another
/// shape) and writes one node output (optionally through a view).
pub struct Kernel {
    pub op: Box<dyn GpuOp>,
    pub inputs: Vec<(usize, Option<Vec<usize>>)>,
    pub output: (usize, Option<Vec<usize>>),
}

impl Kernel {
    /// `op` reading the given node inputs as they are, writing output 0.
    pub fn new(op: impl GpuOp + 'static, inputs: impl IntoIterator<Item = usize>) -> Kernel {
        Kernel {
            op: Box::new(op),
            inputs: inputs.into_iter().map(|i| (i, None)).collect(),
            output: (0, None),
        }
    }
    /// `op` reading every input the node has (omitted optional ones skipped).
    pub fn over_present(op: impl GpuOp + 'static, cx: &NodeCx) -> Kernel {
        Kernel::new(op, (0..cx.inputs.len()).filter(|&i| cx.has(i)))
    }
}

/// The interface of an op in the graph IR.
pub trait GraphOp {
    /// The ONNX op type (or the fused op's name) for errors and profiles.
    fn kind(&self) -> &'static str;
    /// Output shapes and dtypes; may resolve the op's parameters from constant inputs (Reshape's
    /// shape, Slice's starts) and store them, so later stages read them from the op.
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs>;
    /// The CPU twin on constant inputs (constant folding); `Ok(None)`: not folded, the op runs
    /// on the GPU with its constant inputs uploaded once.
    fn fold(&self, _cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        Ok(None)
    }
    /// Input slots read on the host (shapes, axes, sizes, bounds, constant indices): at load
    /// time they must be constants; a session binds graph inputs feeding them per value.
    fn host_inputs(&self) -> &'static [usize] {
        &[]
    }
    /// True for ops that fold from shapes alone, whatever their inputs (Shape).
    fn folds_from_shapes(&self) -> bool {
        false
    }
    /// The GPU ops computing the node (empty for views).
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>>;
    /// Ops that only relabel data: on the GPU they are views of their input's buffer.
    fn is_view(&self) -> bool {
        false
    }
    /// Ops evaluated only when every input is constant (shape arithmetic).
    fn const_only(&self) -> bool {
        false
    }
    /// Outputs that hold exact integer indices computed on the GPU (int64 in the graph, u32
    /// words in their buffers: ArgMax's, TopK's Indices); the plan labels their buffers u32
    /// and reads them back as integers.
    fn index_outputs(&self) -> &'static [usize] {
        &[]
    }
    /// How many outputs the runtime produces (optional extra ones are refused at import).
    fn max_outputs(&self) -> usize {
        1
    }
    /// True for ops that compute on exact small integers held as f32 on the GPU (bool as 0.0 /
    /// 1.0: comparisons, logic, Where): their int64 / bool outputs are such values (readable as
    /// exact integers, graph outputs included), and their inputs may be int64 / bool values
    /// computed at run time by ops that say the same. Other GPU ops take float32 only.
    fn exact_ints(&self) -> bool {
        false
    }
    /// Lowering for ops that are folded or never run on the GPU.
    fn no_kernel(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        Err(cx.err(format!("{} has no GPU kernel in this build", self.kind())))
    }
}

/// ONNX node attributes, as the importer reads them.
pub trait Attributes {
    fn has(&self, k: &str) -> bool;
    fn int(&self, k: &str, default: i64) -> i64;
    fn float(&self, k: &str, default: f32) -> f32;
    fn ints(&self, k: &str) -> Option<Vec<i64>>;
    fn string(&self, k: &str) -> Option<String>;
    /// A tensor attribute; Err names what is unsupported about it.
    fn tensor(&self, k: &str) -> Option<std::result::Result<HostTensor, String>>;
}

/// An ONNX node as an op's constructor sees it. A constructor returns Err(message) when the node
/// cannot run at all, and records with [`OnnxNode::unsupported`] what else it refuses, so that
/// every issue of a model is reported at once.
pub struct OnnxNode<'a> {
    pub op_type: &'a str,
    pub opset: i64,
    pub n_outputs: usize,
    pub attrs: &'a dyn Attributes,
    /// Our dtype for an ONNX dtype code (`Cast`'s `to`); the importer knows the codes.
    pub dtype_of: fn(i64) -> Option<DType>,
    pub issues: RefCell<Vec<String>>,
}

impl OnnxNode<'_> {
    pub fn unsupported(&self, msg: impl Into<String>) {
        self.issues.borrow_mut().push(msg.into());
    }
    /// Non-negative integers of an ints attribute (empty when absent).
    pub fn sizes(&self, k: &str) -> Vec<usize> {
        self.attrs
            .ints(k)
            .unwrap_or_default()
            .into_iter()
            .map(|x| x.max(0) as usize)
            .collect()
    }
    pub fn flag(&self, k: &str) -> bool {
        self.attrs.int(k, 0) != 0
    }
    /// A string attribute that names one of `choices` (`default` when absent); Err lists them.
    pub fn choice<T: Copy>(&self, k: &str, default: &str, choices: &[(&str, T)]) -> Built<T> {
        let v = self.attrs.string(k).unwrap_or_else(|| default.into());
        if let Some(&(_, t)) = choices.iter().find(|(name, _)| *name == v) {
            return Ok(t);
        }
        let names: Vec<&str> = choices.iter().map(|(name, _)| *name).collect();
        let (last, rest) = names.split_last().unwrap_or((&"", &[]));
        Err(format!("{k} `{v}` ({} or {last})", rest.join(", ")))
    }
}

/// What a constructor returns.
pub type Built<T> = std::result::Result<T, String>;
