//! The memory plan: liveness-based buffer reuse. Every runtime tensor gets a slot (a GPU
//! buffer); view ops (Reshape, Flatten, Squeeze, Unsqueeze, Identity) share their input's slot.
//! Walking the nodes in order, a node's outputs take a free slot of the same element count (or
//! a new one) before its inputs are released, so no op reads and writes one buffer; a slot is
//! released after the last reader of every tensor in it. Graph inputs and outputs keep slots of
//! their own (the host writes and reads them). A tensor may also be a part of its root's slot
//! (`offset`): the inputs of a Concat written in place (`plan::memory_layout`); the root's slot
//! is then taken at the first definition of any of its parts.

use std::collections::HashMap;

#[derive(Debug, Clone, Default)]
pub struct MemoryPlan {
    /// Slot of each tensor (indexed like the tensors given to `plan`); None for tensors that
    /// need no buffer (constants).
    pub slot: Vec<Option<usize>>,
    /// Element offset of each tensor in its slot (0 but for the parts of a Concat in place).
    pub offset: Vec<usize>,
    /// Element count of each slot.
    pub slot_numel: Vec<usize>,
    /// Bytes of all slots together: the peak GPU memory for activations.
    pub peak_bytes: u64,
    /// Bytes without reuse (one buffer per tensor), for comparison.
    pub naive_bytes: u64,
    /// Concat nodes whose inputs are written in place (no dispatch of their own).
    pub in_place: Vec<usize>,
}

/// One runtime tensor: its element count, the node that defines it (None: a graph input),
/// the alias root (itself unless it is a view), and whether it must keep its own slot.
#[derive(Debug, Clone)]
pub struct Tensor {
    pub numel: usize,
    pub def: Option<usize>,
    pub root: usize,
    pub pinned: bool,
    /// Index of the last node reading it (None: never read).
    pub last_use: Option<usize>,
    /// Element offset in the root's buffer.
    pub offset: usize,
}

pub fn plan(tensors: &[Tensor], n_nodes: usize) -> MemoryPlan {
    let n = tensors.len();
    // Lifetime of a root = from the first definition of any of its aliases (a graph input
    // among them: from the start) through the last use of any of them.
    let mut end: Vec<Option<usize>> = vec![None; n];
    let mut start: Vec<Option<usize>> = tensors.iter().map(|t| t.def).collect();
    let mut pinned = vec![false; n];
    for t in tensors {
        let r = t.root;
        end[r] = end[r].max(t.last_use).max(t.def);
        start[r] = match (start[r], t.def) {
            (Some(a), Some(b)) => Some(a.min(b)),
            _ => None,
        };
        pinned[r] |= t.pinned;
    }
    let mut slot = vec![None; n];
    let mut slot_numel: Vec<usize> = Vec::new();
    let mut free: HashMap<usize, Vec<usize>> = HashMap::new();
    let mut naive = 0u64;
    let take = |numel: usize,
                slot_numel: &mut Vec<usize>,
                free: &mut HashMap<usize, Vec<usize>>,
                reuse: bool| {
        if reuse {
            if let Some(s) = free.get_mut(&numel).and_then(|v| v.pop()) {
                return s;
            }
        }
        slot_numel.push(numel);
        slot_numel.len() - 1
    };
    // Graph inputs (and other node-less roots) first.
    for (i, t) in tensors.iter().enumerate() {
        if t.root == i && start[i].is_none() {
            slot[i] = Some(take(t.numel, &mut slot_numel, &mut free, false));
            naive += 4 * t.numel as u64;
        }
    }
    let mut by_def: Vec<Vec<usize>> = vec![Vec::new(); n_nodes];
    let mut by_end: Vec<Vec<usize>> = vec![Vec::new(); n_nodes];
    for (i, t) in tensors.iter().enumerate() {
        if t.root == i {
            if let Some(d) = start[i] {
                by_def[d].push(i);
            }
            if let (Some(e), false) = (end[i], pinned[i]) {
                by_end[e].push(i);
            }
        }
    }
    for k in 0..n_nodes {
        for &i in &by_def[k] {
            slot[i] = Some(take(
                tensors[i].numel,
                &mut slot_numel,
                &mut free,
                !pinned[i],
            ));
            naive += 4 * tensors[i].numel as u64;
        }
        for &i in &by_end[k] {
            if let Some(s) = slot[i] {
                free.entry(tensors[i].numel).or_default().push(s);
            }
        }
    }
    for i in 0..n {
        slot[i] = slot[tensors[i].root];
    }
    let peak = slot_numel.iter().map(|&e| 4 * e.max(1) as u64).sum();
    MemoryPlan {
        slot,
        offset: tensors.iter().map(|t| t.offset).collect(),
        slot_numel,
        peak_bytes: peak,
        naive_bytes: naive,
        in_place: Vec::new(),
    }
}
