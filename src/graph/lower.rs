//! Lowering: each IR node to the GPU op(s) of `crate::ops` that compute it (`GraphOp::lower`),
//! with the value ids they read and write. Views (Reshape & co.) lower to nothing; a 1-D Conv
//! runs as a 2-D one through reshaped views. Every node that cannot be lowered is reported, all
//! at once, before any GPU work (`plan::validate`).

use crate::error::Result;
use crate::graph::ir::*;
use crate::ops;

/// One GPU op of a lowered node: reads `inputs` (each optionally viewed with another shape),
/// writes `output` (optionally through a view).
pub struct Step {
    pub node: usize,
    pub label: String,
    pub op: Box<dyn ops::Op>,
    pub inputs: Vec<(ValueId, Option<Vec<usize>>)>,
    pub output: (ValueId, Option<Vec<usize>>),
}

/// How an int64 / bool value computed at run time is held in its (4-byte) GPU buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntRepr {
    /// u32 indices (ArgMax).
    U32,
    /// Exact small integers as f32, bools as 0.0 / 1.0 (ops whose `GraphOp::exact_ints` holds).
    ExactF32,
}

/// The GPU form of runtime integer value `v`, from its producer (through views); None for an
/// integer graph input or a value of an op that computes no integers on the GPU.
pub fn int_repr(g: &Graph, v: ValueId) -> Option<IntRepr> {
    let n = g.nodes.iter().find(|n| n.outputs.contains(&v))?;
    // Index outputs (ArgMax's, TopK's Indices: `GraphOp::index_outputs`) are u32 words.
    let k = n.outputs.iter().position(|&o| o == v)?;
    if n.op.graph_op().index_outputs().contains(&k) {
        return Some(IntRepr::U32);
    }
    if n.op.is_view() {
        return n.input(0).and_then(|i| int_repr(g, i));
    }
    n.op.graph_op().exact_ints().then_some(IntRepr::ExactF32)
}

/// The GPU steps computing node `idx` (empty for views).
pub fn lower(g: &Graph, idx: usize) -> Result<Vec<Step>> {
    let node = &g.nodes[idx];
    let op = node.op.graph_op();
    // Every data input of a GPU op must be float32 at run time, or an exact small integer (a
    // bool) read by an op computing on those.
    for &id in node.inputs.iter().flatten() {
        let v = &g.values[id];
        if v.dtype == DType::F32 || v.konst.is_some() || op.is_view() {
            continue;
        }
        let repr = int_repr(g, id);
        if op.exact_ints() && repr == Some(IntRepr::ExactF32) {
            continue;
        }
        let why = match repr {
            Some(IntRepr::U32) if op.exact_ints() => {
                " (ArgMax indices are uint32 on the GPU; comparisons and logic take bools and floats)"
            }
            _ if op.exact_ints() => {
                " (only bools and exact small integers computed by comparisons, logic and Where)"
            }
            _ => "",
        };
        return Err(node.err(format!(
            "input `{}` is {} at run time; GPU ops take float32{why}",
            v.name,
            v.dtype.name()
        )));
    }
    // Nothing to compute for empty outputs.
    if node
        .outputs
        .iter()
        .all(|&o| g.values[o].shape.iter().product::<usize>() == 0)
    {
        return Ok(vec![]);
    }
    let label = format!("{} ({})", node.name, op.kind());
    let value = |i: usize| {
        node.input(i)
            .ok_or_else(|| node.err(format!("input {i} is required")))
    };
    op.lower(&g.node_cx(idx))?
        .into_iter()
        .map(|k| {
            let output = node
                .outputs
                .get(k.output.0)
                .copied()
                .ok_or_else(|| node.err("has no output"))?;
            Ok(Step {
                node: idx,
                label: label.clone(),
                op: k.op,
                inputs: k
                    .inputs
                    .into_iter()
                    .map(|(i, view)| Ok((value(i)?, view)))
                    .collect::<Result<_>>()?,
                output: (output, k.output.1),
            })
        })
        .collect()
}
