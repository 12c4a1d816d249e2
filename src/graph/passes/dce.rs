//! Dead-node removal: drops nodes whose outputs are all constant (folded) or reach no graph
//! output, and keeps only the values still referenced.

use crate::graph::ir::*;

/// Returns the number of nodes removed.
pub fn run(g: &mut Graph) -> usize {
    let before = g.nodes.len();
    let mut live = vec![false; g.values.len()];
    for &o in &g.outputs {
        live[o] = true;
    }
    let mut keep = vec![false; g.nodes.len()];
    for (i, n) in g.nodes.iter().enumerate().rev() {
        let needed = n
            .outputs
            .iter()
            .any(|&o| live[o] && g.values[o].konst.is_none());
        if needed {
            keep[i] = true;
            for v in n.inputs.iter().flatten() {
                live[*v] = true;
            }
        }
    }
    let mut k = keep.iter();
    g.nodes.retain(|_| *k.next().unwrap_or(&false));
    before - g.nodes.len()
}
