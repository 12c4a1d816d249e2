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

/// The GPU steps computing node `idx` (empty for views).
pub fn lower(g: &Graph, idx: usize) -> Result<Vec<Step>> {
    let node = &g.nodes[idx];
    let op = node.op.graph_op();
    // Every data input of a GPU op must be float32 at run time.
    for v in node.inputs.iter().flatten() {
        let v = &g.values[*v];
        if v.dtype != DType::F32 && v.konst.is_none() && !op.is_view() {
            return Err(node.err(format!(
                "input `{}` is {} at run time; GPU ops take float32",
                v.name,
                v.dtype.name()
            )));
        }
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
