//! Elementwise fusion by construction (issue 17): a rule of the rewriter that grows, from a root
//! elementwise node, the maximal tree of elementwise producers read only inside it (unary
//! activations and math, binary arithmetic with scalars, constants or any broadcast operand,
//! earlier fused nodes) into one expression, canonicalises it, and then
//! - absorbs it into the epilogue of the Conv / MatMul / Gemm that produces its one non-trivial
//!   input when the expression is an epilogue form (an activation, a residual add, or both);
//! - else replaces the tree by one `FusedElementwise` node (one generated kernel), or by a
//!   `Unary` when the canonical form is a single activation (x * sigmoid(x) -> Silu).
//!
//! Canonical forms do not depend on the exporter's order: a product is flattened into its
//! factors and one constant (Mul in any nesting and order, Div by a constant as Mul by its
//! inverse), then rewritten where it holds x * sigmoid(x) (SiLU), x * hardsigmoid(x) or
//! x * relu6(x + 3) / 6 (hard-swish), relu6(x + 3) / 6 (hard-sigmoid), x * 0.5 * (1 + erf(x /
//! sqrt 2)) (GELU) or x * 0.5 * (1 + tanh(sqrt(2 / pi) (x + 0.044715 x^3))) (tanh GELU);
//! Max / Min with a constant are Clip, nested Clips one Clip; constant subtrees fold.
//! Runs after `passes::fuse`'s rules (their subgraph matches see the nodes as exported), to a
//! fixed point: a chain grows root by root, each root absorbing the fused node before it.

use crate::graph::ir::*;
use crate::graph::rewrite::{self, Rewriter, Rule};
use crate::ops::fused_elementwise::{FusedElementwise, Operand, Step, MAX_INPUTS, MAX_STEPS};

/// How deep a tree grows (bounds the recursion; chains in models are far shorter).
const MAX_DEPTH: usize = 64;
/// The largest subtree an operand may bring in: a value read twice inside a tree is computed
/// twice there (cheaper than a round trip through memory), so a ladder of such diamonds would
/// grow exponentially; past this size the operand stays a leaf.
const MAX_SUBTREE: usize = 2 * MAX_STEPS;

/// (trees fused into one node, trees absorbed into a producer's epilogue).
pub fn run(g: &mut Graph) -> (usize, usize) {
    const RULES: [Rule; 2] = [into_epilogue, fuse_tree];
    let n = rewrite::run(g, &RULES);
    (n[1], n[0])
}

/// An expression over graph values.
#[derive(Clone, Debug, PartialEq)]
enum Expr {
    Leaf(ValueId),
    Const(f32),
    Un(Unary, Box<Expr>),
    Bin(Binary, Box<Expr>, Box<Expr>),
}

use Expr::{Bin, Const, Leaf, Un};

fn un(u: Unary, a: Expr) -> Expr {
    Un(u, Box::new(a))
}
fn bin(b: Binary, a: Expr, c: Expr) -> Expr {
    Bin(b, Box::new(a), Box::new(c))
}

/// A grown tree: its expression, the graph nodes it covers and every leaf read (once per read).
struct Tree {
    expr: Expr,
    nodes: usize,
    reads: Vec<ValueId>,
}

/// Ops a tree may cover: float elementwise math (not the comparisons, logic and casts).
fn fusable(op: &Op) -> bool {
    match op {
        Op::Unary(u) => !matches!(u, Unary::Not | Unary::ToBool),
        Op::Binary(b) => !b.is_predicate(),
        Op::FusedElementwise(_) => true,
        Op::Variadic(_) => true,
        _ => false,
    }
}

fn is_f32(rw: &Rewriter, v: ValueId) -> bool {
    rw.graph().values[v].dtype == DType::F32
}

/// The tree rooted at node `root` (None when it is not elementwise or reads non-float values).
fn grow(rw: &Rewriter, root: usize) -> Option<Tree> {
    let n = rw.node(root);
    if !fusable(&n.op) || n.outputs.len() != 1 || !is_f32(rw, n.outputs[0]) {
        return None;
    }
    let mut t = Tree {
        expr: Const(0.0),
        nodes: 0,
        reads: Vec::new(),
    };
    t.expr = node_expr(rw, n, &mut t, 0)?;
    Some(t)
}

/// The expression node `n` computes, its operands grown.
fn node_expr(rw: &Rewriter, n: &Node, t: &mut Tree, depth: usize) -> Option<Expr> {
    t.nodes += 1;
    Some(match &n.op {
        Op::Unary(u) => un(*u, operand(rw, n.input(0)?, t, depth)?),
        Op::Binary(b) => bin(
            *b,
            operand(rw, n.input(0)?, t, depth)?,
            operand(rw, n.input(1)?, t, depth)?,
        ),
        Op::FusedElementwise(f) => {
            let ins = (0..f.inputs)
                .map(|k| operand(rw, n.input(k)?, t, depth))
                .collect::<Option<Vec<_>>>()?;
            program_expr(f, &ins)
        }
        // Sum / Mean / Max / Min of N inputs: the left fold of the binary step (Mean scaled).
        Op::Variadic(v) => {
            let ins = (0..n.inputs.len())
                .map(|k| operand(rw, n.input(k)?, t, depth))
                .collect::<Option<Vec<_>>>()?;
            let count = ins.len();
            let mut it = ins.into_iter();
            let first = it.next()?;
            let e = it.fold(first, |a, b| bin(v.step(), a, b));
            if *v == crate::ops::elementwise::Variadic::Mean {
                bin(Binary::Mul, e, Const(1.0 / count as f32))
            } else {
                e
            }
        }
        _ => return None,
    })
}

/// Operand `v`: a scalar constant, the tree of its producer when only this tree reads it, else
/// a leaf.
fn operand(rw: &Rewriter, v: ValueId, t: &mut Tree, depth: usize) -> Option<Expr> {
    if let Some(c) = rw.scalar(Some(v)) {
        return Some(Const(c));
    }
    if !is_f32(rw, v) {
        return None;
    }
    if depth < MAX_DEPTH && rw.single_use(v) {
        if let Some(p) = rw.producer(Some(v), fusable) {
            if p.outputs.len() == 1 {
                let (nodes, reads) = (t.nodes, t.reads.len());
                match node_expr(rw, p, t, depth + 1) {
                    Some(e) if size(&e, MAX_SUBTREE) <= MAX_SUBTREE => return Some(e),
                    Some(_) => {
                        t.nodes = nodes;
                        t.reads.truncate(reads);
                    }
                    None => return None,
                }
            }
        }
    }
    t.reads.push(v);
    Some(Leaf(v))
}

/// The node count of `e`, counted up to `cap` (past it: some value above `cap`).
fn size(e: &Expr, cap: usize) -> usize {
    fn go(e: &Expr, n: &mut usize, cap: usize) {
        *n += 1;
        if *n > cap {
            return;
        }
        match e {
            Un(_, a) => go(a, n, cap),
            Bin(_, a, b) => {
                go(a, n, cap);
                go(b, n, cap);
            }
            _ => {}
        }
    }
    let mut n = 0;
    go(e, &mut n, cap);
    n
}

/// A fused node's program as an expression over its inputs' expressions.
fn program_expr(f: &FusedElementwise, ins: &[Expr]) -> Expr {
    let mut steps: Vec<Expr> = Vec::with_capacity(f.steps.len());
    let get = |s: &[Expr], o: Operand| match o {
        Operand::Input(k) => ins[k].clone(),
        Operand::Step(k) => s[k].clone(),
        Operand::Const(c) => Const(c),
    };
    for st in &f.steps {
        let e = match *st {
            Step::Unary(u, a) => un(u, get(&steps, a)),
            Step::Binary(b, a, c) => bin(b, get(&steps, a), get(&steps, c)),
        };
        steps.push(e);
    }
    steps.pop().unwrap_or(Const(0.0))
}

// ---- Canonical forms ----

fn near(v: f32, want: f32) -> bool {
    (v - want).abs() <= 1e-5 * want.abs().max(1e-30)
}

/// `e` in canonical form (children first).
fn canon(e: Expr) -> Expr {
    let e = match e {
        Un(u, a) => un(u, canon(*a)),
        Bin(b, a, c) => bin(b, canon(*a), canon(*c)),
        e => e,
    };
    let e = match e {
        Un(u, a) => match *a {
            Const(c) => Const(u.apply(c)),
            a => clip_merge(u, a),
        },
        Bin(b, a, c) => match (*a, *c) {
            (Const(x), Const(y)) => Const(b.apply(x, y)),
            // max(t, lo) / min(t, hi): a one-sided Clip, so bounds merge.
            (t, Const(lo)) | (Const(lo), t) if b == Binary::Max && !lo.is_nan() => clip_merge(
                Unary::Clip {
                    min: lo,
                    max: f32::INFINITY,
                },
                t,
            ),
            (t, Const(hi)) | (Const(hi), t) if b == Binary::Min && !hi.is_nan() => clip_merge(
                Unary::Clip {
                    min: f32::NEG_INFINITY,
                    max: hi,
                },
                t,
            ),
            (a, c) => bin(b, a, c),
        },
        e => e,
    };
    if is_product(&e) {
        return product(e);
    }
    e
}

/// Clip of a Clip or Relu: one Clip where the bounds overlap.
fn clip_merge(u: Unary, a: Expr) -> Expr {
    let Unary::Clip { min, max } = u else {
        return un(u, a);
    };
    let inner = match &a {
        Un(Unary::Clip { min, max }, t) => Some((*min, *max, t)),
        Un(Unary::Relu, t) => Some((0.0, f32::INFINITY, t)),
        _ => None,
    };
    if let Some((lo, hi, t)) = inner {
        let (lo, hi) = (lo.max(min), hi.min(max));
        if lo <= hi {
            return un(Unary::Clip { min: lo, max: hi }, (**t).clone());
        }
    }
    un(u, a)
}

fn is_product(e: &Expr) -> bool {
    match e {
        Bin(Binary::Mul, _, _) => true,
        Bin(Binary::Div, _, c) => matches!(**c, Const(v) if v != 0.0),
        _ => false,
    }
}

/// The factors of a product and its constant: Mul in any nesting, Div by a nonzero constant.
fn factors(e: &Expr, out: &mut Vec<Expr>, k: &mut f32) {
    match e {
        Bin(Binary::Mul, a, c) => {
            factors(a, out, k);
            factors(c, out, k);
        }
        Bin(Binary::Div, a, c) if matches!(**c, Const(v) if v != 0.0) => {
            factors(a, out, k);
            if let Const(v) = **c {
                *k /= v;
            }
        }
        Const(v) => *k *= v,
        e => out.push(e.clone()),
    }
}

fn flat(e: &Expr) -> (Vec<Expr>, f32) {
    let (mut f, mut k) = (Vec::new(), 1.0);
    factors(e, &mut f, &mut k);
    (f, k)
}

/// `k` with `by` taken out, rounded to 1 when it was `by` (so x / 6 * 6 leaves no scale).
fn take(k: f32, by: f32) -> f32 {
    let r = k / by;
    if near(r, 1.0) {
        1.0
    } else {
        r
    }
}

/// a + b in either order, as (the operand satisfying `f`, the other).
fn sum_with(e: &Expr, f: impl Fn(&Expr) -> bool) -> Option<(&Expr, &Expr)> {
    let Bin(Binary::Add, a, b) = e else {
        return None;
    };
    if f(a) {
        Some((a, b))
    } else if f(b) {
        Some((b, a))
    } else {
        None
    }
}

fn is_const(e: &Expr, want: f32) -> bool {
    matches!(e, Const(v) if near(*v, want))
}

/// x when `e` is relu6(x + 3) (Clip [0, 6] of x + 3).
fn relu6_plus3(e: &Expr) -> Option<&Expr> {
    let Un(Unary::Clip { min, max }, a) = e else {
        return None;
    };
    if *min != 0.0 || *max != 6.0 {
        return None;
    }
    sum_with(a, |t| is_const(t, 3.0)).map(|(_, x)| x)
}

/// x when `e` is hardsigmoid(x) with torch's hard-swish constants (1/6, 1/2).
fn hard_sigmoid_of(e: &Expr) -> Option<&Expr> {
    match e {
        Un(Unary::HardSigmoid { alpha, beta }, x)
            if near(*alpha, 1.0 / 6.0) && near(*beta, 0.5) =>
        {
            Some(x)
        }
        _ => None,
    }
}

/// x when `e` is Pow(x, n).
fn pow_of(e: &Expr, n: f32) -> Option<&Expr> {
    match e {
        Bin(Binary::Pow, x, c) if is_const(c, n) => Some(x),
        _ => None,
    }
}

/// x when the factors `f` are x^3: Pow(x, 3), x * x * x or x * Pow(x, 2), any order.
fn cube_of(f: &[Expr]) -> Option<&Expr> {
    match f {
        [a] => pow_of(a, 3.0),
        [a, b] if pow_of(b, 2.0) == Some(a) => Some(a),
        [a, b] if pow_of(a, 2.0) == Some(b) => Some(b),
        [a, b, c] if a == b && b == c => Some(a),
        _ => None,
    }
}

/// x when `e` is 1 + erf(x / sqrt 2).
fn erf_gelu_of(e: &Expr) -> Option<Expr> {
    let (_, t) = sum_with(e, |t| is_const(t, 1.0))?;
    let Un(Unary::Erf, y) = t else { return None };
    let (f, k) = flat(y);
    (f.len() == 1 && near(k, std::f32::consts::FRAC_1_SQRT_2)).then(|| f[0].clone())
}

/// x when `e` is 1 + tanh(sqrt(2 / pi) (x + 0.044715 x^3)).
fn tanh_gelu_of(e: &Expr) -> Option<Expr> {
    let (_, t) = sum_with(e, |t| is_const(t, 1.0))?;
    let Un(Unary::Tanh, z) = t else { return None };
    let (f, k) = flat(z);
    if f.len() != 1 || !near(k, (2.0 / std::f32::consts::PI).sqrt()) {
        return None;
    }
    let Bin(Binary::Add, a, b) = &f[0] else {
        return None;
    };
    for (x, c) in [(a, b), (b, a)] {
        let (cf, ck) = flat(c);
        if near(ck, 0.044715) && cube_of(&cf) == Some(&**x) {
            return Some((**x).clone());
        }
    }
    None
}

/// A product rewritten where it holds an activation (see the module doc); untouched otherwise,
/// so a product with no such form keeps the exporter's exact arithmetic.
fn product(e: Expr) -> Expr {
    let (mut f, mut k) = flat(&e);
    let mut changed = false;
    // relu6(x + 3) / 6 -> hardsigmoid(x)
    if let Some(i) = f.iter().position(|t| relu6_plus3(t).is_some()) {
        if near(k * 6.0, 1.0) {
            let x = relu6_plus3(&f[i]).cloned().unwrap_or(Const(0.0));
            f[i] = un(
                Unary::HardSigmoid {
                    alpha: 1.0 / 6.0,
                    beta: 0.5,
                },
                x,
            );
            k = take(k, 1.0 / 6.0);
            changed = true;
        }
    }
    // x * sigmoid(x) -> silu(x); x * hardsigmoid(x) -> hardswish(x)
    'pairs: loop {
        for j in 0..f.len() {
            let (act, x) = match &f[j] {
                Un(Unary::Sigmoid, x) => (Unary::Silu, (**x).clone()),
                t => match hard_sigmoid_of(t) {
                    Some(x) => (Unary::HardSwish, x.clone()),
                    None => continue,
                },
            };
            if let Some(i) = f.iter().position(|t| *t == x) {
                f[i] = un(act, x);
                f.remove(j);
                changed = true;
                continue 'pairs;
            }
        }
        break;
    }
    // x * 0.5 * (1 + erf(x / sqrt 2)) -> gelu(x), and the tanh form
    if near(k, 0.5) {
        for j in 0..f.len() {
            let (act, x) = match (erf_gelu_of(&f[j]), tanh_gelu_of(&f[j])) {
                (Some(x), _) => (Unary::Gelu, x),
                (None, Some(x)) => (Unary::GeluTanh, x),
                _ => continue,
            };
            let Some(i) = f.iter().position(|t| *t == x) else {
                continue;
            };
            f[i] = un(act, x);
            f.remove(j);
            k = take(k, 0.5);
            changed = true;
            break;
        }
    }
    if !changed {
        return e;
    }
    let mut it = f.into_iter();
    let Some(first) = it.next() else {
        return Const(k);
    };
    let p = it.fold(first, |a, b| bin(Binary::Mul, a, b));
    if k == 1.0 {
        p
    } else {
        bin(Binary::Mul, p, Const(k))
    }
}

// ---- Epilogue absorption ----

/// (producer value, activation, residual) of an epilogue form: act(v), act(v + r), act(v) + r,
/// v + r; each way round for the sums.
type Form = (ValueId, Option<Unary>, Option<(ValueId, bool)>);

fn epilogue_forms(e: &Expr) -> Vec<Form> {
    let mut out = Vec::new();
    let leaves = |a: &Expr, b: &Expr| match (a, b) {
        (Leaf(x), Leaf(y)) if x != y => vec![(*x, *y), (*y, *x)],
        _ => vec![],
    };
    match e {
        Un(a, x) if a.fuses_into_epilogue() => match &**x {
            Leaf(v) => out.push((*v, Some(*a), None)),
            Bin(Binary::Add, p, q) => {
                for (v, r) in leaves(p, q) {
                    out.push((v, Some(*a), Some((r, true))));
                }
            }
            _ => {}
        },
        Bin(Binary::Add, p, q) => {
            for (x, y) in [(p, q), (q, p)] {
                match (&**x, &**y) {
                    (Un(a, v), Leaf(r)) if a.fuses_into_epilogue() => {
                        if let Leaf(v) = **v {
                            if v != *r {
                                out.push((v, Some(*a), Some((*r, false))));
                            }
                        }
                    }
                    (Leaf(v), Leaf(r)) if v != r => out.push((*v, None, Some((*r, false)))),
                    _ => {}
                }
            }
        }
        _ => {}
    }
    out
}

/// The epilogue `ep` extended by `act` and a residual (`before`: added before the activation),
/// when it can hold them.
fn extend(ep: Epilogue, act: Option<Unary>, res: Option<bool>) -> Option<Epilogue> {
    let mut ep = ep;
    match (act, res) {
        (Some(a), None) => {
            // act(y + r) with r already in: still one epilogue; act after "+ r" is not.
            if ep.activation.is_some() || ep.residual == Some(Residual::AfterActivation) {
                return None;
            }
            ep.activation = Some(a);
        }
        (Some(a), Some(before)) => {
            if ep != Epilogue::none() {
                return None;
            }
            ep.activation = Some(a);
            ep.residual = Some(if before {
                Residual::BeforeActivation
            } else {
                Residual::AfterActivation
            });
        }
        (None, Some(_)) => {
            if ep.residual.is_some() {
                return None;
            }
            ep.residual = Some(if ep.activation.is_none() {
                Residual::BeforeActivation
            } else {
                Residual::AfterActivation
            });
        }
        (None, None) => return None,
    }
    Some(ep)
}

/// The producer's epilogue `ep` extended by an activation and a residual (`res`: the value and
/// whether it comes before the activation), the residual joining `inputs` as input 3 (after
/// the bias / C slot, present or not); None when it cannot hold them or the residual does not
/// have the output's shape `out` (a transformer block's x + proj(attn) and h + fc2 do).
fn joined(
    rw: &Rewriter,
    ep: Epilogue,
    (act, res): (Option<Unary>, Option<(ValueId, bool)>),
    out: &[usize],
    inputs: &mut Vec<Option<ValueId>>,
) -> Option<Epilogue> {
    if res.is_some_and(|(r, _)| rw.shape(r) != out) {
        return None;
    }
    let ep = extend(ep, act, res.map(|r| r.1))?;
    if let Some((r, _)) = res {
        inputs.resize(3, None);
        inputs.push(Some(r));
    }
    Some(ep)
}

/// The tree at `root` in an epilogue form over a Conv, MatMul or Gemm (activation and residual)
/// whose output only the tree reads: the producer with that epilogue.
fn into_epilogue(rw: &mut Rewriter, root: usize) -> bool {
    let Some(t) = grow(rw, root) else {
        return false;
    };
    let e = canon(t.expr);
    for (v, act, res) in epilogue_forms(&e) {
        let reads = t.reads.iter().filter(|&&x| x == v).count();
        if rw.readers(v) != Some(reads) {
            continue;
        }
        let Some(p) = rw.producer(Some(v), |o| {
            matches!(o, Op::Conv(_) | Op::MatMul(_) | Op::Gemm(_))
        }) else {
            continue;
        };
        let out = rw.shape(v).to_vec();
        let mut inputs = p.inputs.clone();
        let op = match p.op.clone() {
            Op::Conv(mut c) if out.len() == 4 => {
                let Some(ep) = joined(rw, c.epilogue, (act, res), &out, &mut inputs) else {
                    continue;
                };
                c.epilogue = ep;
                Op::Conv(c)
            }
            Op::MatMul(mut m) => {
                let Some(ep) = joined(rw, m.epilogue, (act, res), &out, &mut inputs) else {
                    continue;
                };
                m.epilogue = ep;
                Op::MatMul(m)
            }
            Op::Gemm(mut m) => {
                let Some(ep) = joined(rw, m.epilogue, (act, res), &out, &mut inputs) else {
                    continue;
                };
                m.epilogue = ep;
                Op::Gemm(m)
            }
            _ => continue,
        };
        rw.replace(root, op, inputs);
        return true;
    }
    false
}

/// A tree of two or more nodes -> one FusedElementwise (or one Unary when that is its form).
fn fuse_tree(rw: &mut Rewriter, root: usize) -> bool {
    let Some(t) = grow(rw, root) else {
        return false;
    };
    if t.nodes < 2 {
        return false;
    }
    let e = canon(t.expr);
    if let Un(u, x) = &e {
        if let Leaf(v) = **x {
            rw.replace(root, Op::Unary(*u), vec![Some(v)]);
            return true;
        }
    }
    let mut leaves: Vec<ValueId> = Vec::new();
    let mut steps = Vec::new();
    let Operand::Step(_) = emit(&e, &mut leaves, &mut steps) else {
        return false; // a bare leaf or constant: nothing to run
    };
    if leaves.is_empty() || leaves.len() > MAX_INPUTS || steps.len() > MAX_STEPS {
        return false;
    }
    let f = FusedElementwise {
        inputs: leaves.len(),
        steps,
    };
    rw.replace(
        root,
        Op::FusedElementwise(f),
        leaves.into_iter().map(Some).collect(),
    );
    true
}

/// `e` as program steps (post-order), leaves numbered by first use.
fn emit(e: &Expr, leaves: &mut Vec<ValueId>, steps: &mut Vec<Step>) -> Operand {
    match e {
        Leaf(v) => Operand::Input(leaves.iter().position(|x| x == v).unwrap_or_else(|| {
            leaves.push(*v);
            leaves.len() - 1
        })),
        Const(c) => Operand::Const(*c),
        Un(u, a) => {
            let a = emit(a, leaves, steps);
            steps.push(Step::Unary(*u, a));
            Operand::Step(steps.len() - 1)
        }
        Bin(b, a, c) => {
            let a = emit(a, leaves, steps);
            let c = emit(c, leaves, steps);
            steps.push(Step::Binary(*b, a, c));
            Operand::Step(steps.len() - 1)
        }
    }
}
