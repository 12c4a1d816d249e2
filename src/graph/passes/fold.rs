//! Shape inference interleaved with constant folding: walks the nodes in order, infers each
//! node's output shapes (which may read constants produced just before, e.g. a Reshape whose
//! target shape comes out of Shape -> Gather -> Concat) and evaluates on the CPU
//! (`GraphOp::fold`, the op's CPU twin) every node whose inputs are all constant (Shape always:
//! shapes are static).

use crate::error::Result;
use crate::graph::ir::*;
use crate::graph::shapes;

/// Returns the number of nodes folded into constants.
pub fn run(g: &mut Graph) -> Result<usize> {
    let mut folded = 0;
    for i in 0..g.nodes.len() {
        shapes::infer_node(g, i)?;
        let node = &g.nodes[i];
        let op = node.op.graph_op();
        let all_const = node
            .inputs
            .iter()
            .flatten()
            .all(|&v| g.values[v].konst.is_some());
        if !(op.folds_from_shapes() || all_const) {
            continue;
        }
        if let Some(outs) = op.fold(&g.node_cx(i))? {
            let ids = g.nodes[i].outputs.clone();
            for (id, t) in ids.into_iter().zip(outs) {
                g.set_const(id, t);
            }
            folded += 1;
        }
    }
    Ok(folded)
}
