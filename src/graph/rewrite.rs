//! The rewriter the fusions run on: it owns the node order, each value's producer and use count,
//! so a fusion is a small rule that matches backwards from one node (the root, whose outputs the
//! fused node takes over), checks, and replaces. The replacement takes the root's place in the
//! order, which keeps it topological: every input of a fused node is an input of some matched
//! node, and all of those come before the root. Nodes whose outputs lose their last reader are
//! removed as the rewrite goes (dead-node removal, incrementally).
//!
//! A pass is a list of rules applied to a fixed point: sweeps over the nodes in order, each rule
//! tried at each node, until a sweep changes nothing. Bookkeeping is incremental, so a sweep costs
//! O(nodes x rules) plus the matches; sweeps are few (the longest chain of fusions that feed
//! each other).

use crate::graph::ir::*;

/// A rule tries to rewrite at node `root`; true when it did.
pub type Rule = fn(&mut Rewriter, usize) -> bool;

pub struct Rewriter<'g> {
    g: &'g mut Graph,
    live: Vec<bool>,
    /// Nodes a replacement puts before the root's slot (placed at the end of the sweep).
    before: Vec<Vec<Node>>,
    producer: Vec<Option<usize>>,
    uses: Vec<usize>,
    is_output: Vec<bool>,
}

impl<'g> Rewriter<'g> {
    fn new(g: &'g mut Graph) -> Rewriter<'g> {
        let nv = g.values.len();
        let mut producer = vec![None; nv];
        let mut uses = vec![0; nv];
        let mut is_output = vec![false; nv];
        for (i, n) in g.nodes.iter().enumerate() {
            for &o in &n.outputs {
                producer[o] = Some(i);
            }
            for &v in n.inputs.iter().flatten() {
                uses[v] += 1;
            }
        }
        for &o in &g.outputs {
            uses[o] += 1;
            is_output[o] = true;
        }
        let n = g.nodes.len();
        Rewriter {
            g,
            live: vec![true; n],
            before: vec![Vec::new(); n],
            producer,
            uses,
            is_output,
        }
    }

    pub fn graph(&self) -> &Graph {
        self.g
    }
    pub fn node(&self, i: usize) -> &Node {
        &self.g.nodes[i]
    }
    pub fn shape(&self, v: ValueId) -> &[usize] {
        &self.g.values[v].shape
    }
    pub fn konst(&self, v: ValueId) -> Option<&HostTensor> {
        self.g.konst(v)
    }

    /// The live node producing `v` when its op satisfies `f`.
    pub fn producer(&self, v: Option<ValueId>, f: impl Fn(&Op) -> bool) -> Option<&Node> {
        let i = (*self.producer.get(v?)?)?;
        let n = &self.g.nodes[i];
        (self.live[i] && f(&n.op)).then_some(n)
    }

    /// The position of `v`'s live producer in the node order.
    pub fn position(&self, v: ValueId) -> Option<usize> {
        self.producer[v].filter(|&i| self.live[i])
    }

    /// `producer`, when `v` is read by exactly one node and is no graph output: the producer
    /// can be folded into its reader.
    pub fn sole_producer(&self, v: Option<ValueId>, f: impl Fn(&Op) -> bool) -> Option<&Node> {
        self.single_use(v?).then_some(())?;
        self.producer(v, f)
    }

    /// True when `v` is read by exactly one node and is no graph output.
    pub fn single_use(&self, v: ValueId) -> bool {
        self.uses[v] == 1 && !self.is_output[v]
    }

    /// How many node inputs read `v`; None when it is a graph output.
    pub fn readers(&self, v: ValueId) -> Option<usize> {
        (!self.is_output[v]).then_some(self.uses[v])
    }

    /// The scalar f32 constant `v`, if it is one.
    pub fn scalar(&self, v: Option<ValueId>) -> Option<f32> {
        v.and_then(|v| self.konst(v))
            .filter(|t| t.numel() == 1 && t.dtype() == DType::F32)
            .map(|t| t.as_f32()[0])
    }

    pub fn add_const(&mut self, name: impl Into<String>, t: HostTensor) -> ValueId {
        let id = self.g.add_const(name, t);
        self.grow();
        id
    }

    /// A new value of a known shape, for a node a replacement adds.
    pub fn add_value(&mut self, name: impl Into<String>, shape: Vec<usize>) -> ValueId {
        let id = self.g.add_value(name, DType::F32);
        self.g.values[id].shape = shape;
        self.g.values[id].known = true;
        self.grow();
        id
    }

    fn grow(&mut self) {
        let nv = self.g.values.len();
        self.producer.resize(nv, None);
        self.uses.resize(nv, 0);
        self.is_output.resize(nv, false);
    }

    /// Replaces node `root` by `op` reading `inputs`, keeping the root's name and outputs.
    pub fn replace(&mut self, root: usize, op: Op, inputs: Vec<Option<ValueId>>) {
        let n = &self.g.nodes[root];
        let node = Node {
            name: n.name.clone(),
            op,
            inputs,
            outputs: n.outputs.clone(),
        };
        self.replace_with(root, Vec::new(), node);
    }

    /// Replaces node `root` by `first` (in order) then `last`, which takes the root's slot.
    pub fn replace_with(&mut self, root: usize, first: Vec<Node>, last: Node) {
        let old = std::mem::replace(&mut self.g.nodes[root], last);
        for n in first.iter().chain([&self.g.nodes[root]]) {
            for &v in n.inputs.iter().flatten() {
                self.uses[v] += 1;
            }
        }
        // Nodes put before the slot are matchable from the next sweep on.
        for &o in &old.outputs {
            self.producer[o] = None;
        }
        for &o in &self.g.nodes[root].outputs {
            self.producer[o] = Some(root);
        }
        self.before[root].extend(first);
        for &v in old.inputs.iter().flatten() {
            self.release(v);
        }
    }

    /// Drops one use of `v`; a producer left without readers is removed, and so on upwards.
    fn release(&mut self, v: ValueId) {
        let mut stack = vec![v];
        while let Some(v) = stack.pop() {
            self.uses[v] -= 1;
            if self.uses[v] > 0 {
                continue;
            }
            let Some(p) = self.producer[v] else { continue };
            let n = &self.g.nodes[p];
            if !self.live[p] || n.outputs.iter().any(|&o| self.uses[o] > 0) {
                continue;
            }
            self.live[p] = false;
            stack.extend(n.inputs.iter().flatten().copied());
        }
    }

    /// The nodes in their new order.
    fn finish(self) {
        let old = std::mem::take(&mut self.g.nodes);
        let mut before = self.before;
        for (i, n) in old.into_iter().enumerate() {
            self.g.nodes.append(&mut before[i]);
            if self.live[i] {
                self.g.nodes.push(n);
            }
        }
    }
}

/// Applies `rules` to a fixed point; returns how often each fired, by rule index.
pub fn run(g: &mut Graph, rules: &[Rule]) -> Vec<usize> {
    let mut fired = vec![0; rules.len()];
    loop {
        let mut rw = Rewriter::new(g);
        let mut changed = false;
        for i in 0..rw.live.len() {
            for (k, rule) in rules.iter().enumerate() {
                if !rw.live[i] {
                    break;
                }
                if rule(&mut rw, i) {
                    fired[k] += 1;
                    changed = true;
                }
            }
        }
        rw.finish();
        if !changed {
            return fired;
        }
    }
}
