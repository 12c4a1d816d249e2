//! Shape inference interleaved with constant folding: walks the nodes in order, infers each
//! node's output shapes (which may read constants produced just before, e.g. a Reshape whose
//! target shape comes out of Shape -> Gather -> Concat) and evaluates on the CPU every node
//! whose inputs are all constant (Shape always: shapes are static).

use crate::error::Result;
use crate::graph::ir::*;
use crate::graph::{cpu, shapes};

/// Returns the number of nodes folded into constants.
pub fn run(g: &mut Graph) -> Result<usize> {
    let mut folded = 0;
    for i in 0..g.nodes.len() {
        shapes::infer_node(g, i)?;
        let node = &g.nodes[i];
        let outs = if matches!(node.op, Op::Shape { .. }) {
            Some(cpu::shape_of(g, node)?)
        } else if node
            .inputs
            .iter()
            .flatten()
            .all(|&v| g.values[v].konst.is_some())
        {
            cpu::eval(g, node)?
        } else {
            None
        };
        if let Some(outs) = outs {
            let ids = g.nodes[i].outputs.clone();
            for (id, t) in ids.into_iter().zip(outs) {
                g.set_const(id, t);
            }
            folded += 1;
        }
    }
    Ok(folded)
}
