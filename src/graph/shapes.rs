//! Static shape inference from the declared input shapes alone (no value_info needed): each
//! node's op states its outputs (`GraphOp::infer`). Ops whose parameters arrive as inputs
//! (Reshape's shape, Slice's starts, Resize's scales, ...) read them from constants, so shape
//! inference runs interleaved with constant folding (`passes::fold`), which turns the Shape ->
//! Gather -> Concat chains of torch export into constants before a Reshape needs them.
//! Resolved parameters are written into the op.

use crate::error::Result;
use crate::graph::ir::*;

/// Infers the output shapes and dtypes of node `idx` (inputs already known).
pub fn infer_node(g: &mut Graph, idx: usize) -> Result<()> {
    let mut op = g.nodes[idx].op.clone();
    let outs = {
        let cx = g.node_cx(idx);
        let outs = op.graph_op_mut().infer(&cx)?;
        if outs.len() != cx.outputs.len() {
            return Err(cx.err(format!(
                "{} outputs expected, the model wires {}",
                outs.len(),
                cx.outputs.len()
            )));
        }
        // A shape from the model's numbers (Reshape, Expand, ConstantOfShape, Tile, ...) must
        // not ask the folding or the plan for more than the limit.
        for ((shape, _), &o) in outs.iter().zip(&g.nodes[idx].outputs) {
            if crate::tensor::checked_numel(shape).is_none() {
                return Err(cx.err(format!(
                    "output `{}` would have shape {shape:?}, more than {} elements (the runtime's limit for one tensor)",
                    g.values[o].name,
                    crate::tensor::MAX_ELEMENTS
                )));
            }
        }
        outs
    };
    let node = &mut g.nodes[idx];
    node.op = op;
    for (&o, (shape, dtype)) in node.outputs.iter().zip(outs) {
        let v = &mut g.values[o];
        v.shape = shape;
        v.known = true;
        v.dtype = dtype;
    }
    Ok(())
}
