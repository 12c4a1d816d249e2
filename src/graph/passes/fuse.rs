//! Fusions, each a local pattern over nodes in topological order:
//! - BatchNormalization after a Conv with constant weights is folded into the weights and bias;
//!   any other BatchNormalization becomes a per-channel Mul + Add with constant operands;
//! - Conv -> Relu / LeakyRelu / Clip and Conv -> Add (residual) become one Conv with an
//!   epilogue (in either order: Conv -> Add -> Relu or Conv -> Relu -> Add).
//! A pattern only fires when the intermediate value has no other reader and is not a graph output.

use std::sync::Arc;

use crate::graph::ir::*;

#[derive(Debug, Default, Clone, Copy)]
pub struct FuseStats {
    pub batchnorm_into_conv: usize,
    pub batchnorm_to_affine: usize,
    pub conv_activation: usize,
    pub conv_residual: usize,
    pub matmul_bias: usize,
}

pub fn run(g: &mut Graph) -> FuseStats {
    let mut st = FuseStats::default();
    batchnorm(g, &mut st);
    conv_epilogues(g, &mut st);
    matmul_bias(g, &mut st);
    st
}

/// MatMul -> Add(bias broadcastable to the product) becomes one MatMul with a bias input.
fn matmul_bias(g: &mut Graph, st: &mut FuseStats) {
    let mut i = 0;
    while i < g.nodes.len() {
        if !matches!(g.nodes[i].op, Op::MatMul) || g.nodes[i].inputs.len() != 2 {
            i += 1;
            continue;
        }
        let y = g.nodes[i].outputs[0];
        let uses = g.use_counts();
        let next = g.nodes.iter().position(|n| n.inputs.contains(&Some(y)));
        let Some(ni) = next.filter(|_| single_use(g, &uses, y)) else {
            i += 1;
            continue;
        };
        let add = g.nodes[ni].clone();
        let other = if add.input(0) == Some(y) {
            add.input(1)
        } else {
            add.input(0)
        };
        let fits = matches!(add.op, Op::Binary(Binary::Add))
            && other.is_some_and(|b| {
                let ys = &g.values[y].shape;
                crate::graph::shapes::broadcast(&add, &g.values[b].shape, ys)
                    .ok()
                    .as_ref()
                    == Some(ys)
                    && add.input(0) != add.input(1)
            });
        if !fits {
            i += 1;
            continue;
        }
        let mut mm = g.nodes.remove(i);
        mm.inputs.push(other);
        mm.outputs = add.outputs.clone();
        // The bias must exist when the product runs: the fused node takes the Add's place.
        g.nodes[ni - 1] = mm;
        st.matmul_bias += 1;
    }
}

/// True when `v` is read by exactly one node and is no graph output.
fn single_use(g: &Graph, uses: &[usize], v: ValueId) -> bool {
    uses[v] == 1 && !g.outputs.contains(&v)
}

fn batchnorm(g: &mut Graph, st: &mut FuseStats) {
    let mut i = 0;
    while i < g.nodes.len() {
        let Op::BatchNorm { epsilon } = g.nodes[i].op else {
            i += 1;
            continue;
        };
        let node = g.nodes[i].clone();
        let params: Option<Vec<Vec<f32>>> = (1..5)
            .map(|k| node.input(k).and_then(|v| g.konst(v)).map(|t| t.as_f32()))
            .collect();
        let Some(p) = params else {
            i += 1;
            continue; // non-constant statistics: left for validation to report
        };
        let (scale, bias, mean, var) = (&p[0], &p[1], &p[2], &p[3]);
        let a: Vec<f32> = (0..scale.len())
            .map(|c| scale[c] / (var[c] + epsilon).sqrt())
            .collect();
        let b: Vec<f32> = (0..scale.len()).map(|c| bias[c] - mean[c] * a[c]).collect();
        let x = node.input(0).unwrap_or(0);
        let y = node.outputs[0];
        let uses = g.use_counts();
        let prod = g.producers();
        // Into a preceding Conv with constant weights (and bias).
        if let Some(&pi) = prod.get(&x) {
            let conv = &g.nodes[pi];
            let fits = matches!(&conv.op, Op::Conv { epi, .. } if epi.act.is_none() && epi.residual.is_none());
            let w = conv.input(1).and_then(|v| g.konst(v)).cloned();
            let cb = match conv.input(2) {
                None => Some(None),
                Some(v) => g.konst(v).map(|t| Some(t.as_f32())),
            };
            if let (true, true, Some(w), Some(cb)) = (fits, single_use(g, &uses, x), w, cb) {
                let cout = w.shape[0];
                if cout == a.len() {
                    let per = (w.numel() / cout.max(1)).max(1);
                    let mut wd = w.as_f32();
                    for (k, v) in wd.iter_mut().enumerate() {
                        *v *= a[k / per];
                    }
                    let cb = cb.unwrap_or_else(|| vec![0.0; cout]);
                    let nb: Vec<f32> = (0..cout).map(|c| cb[c] * a[c] + b[c]).collect();
                    let wname = format!("{}.bn_folded_weight", conv.name);
                    let bname = format!("{}.bn_folded_bias", conv.name);
                    let wid = g.add_const(wname, HostTensor::f32(w.shape.clone(), wd));
                    let bid = g.add_const(bname, HostTensor::f32(vec![cout], nb));
                    let conv = &mut g.nodes[pi];
                    conv.inputs.resize(3, None);
                    conv.inputs[1] = Some(wid);
                    conv.inputs[2] = Some(bid);
                    conv.outputs = vec![y];
                    g.values[y].shape = g.values[x].shape.clone();
                    g.nodes.remove(i);
                    st.batchnorm_into_conv += 1;
                    continue;
                }
            }
        }
        // Otherwise a per-channel affine: y = x * a + b with a, b shaped [C, 1, ...].
        let rank = g.values[x].shape.len();
        let mut cshape = vec![a.len()];
        cshape.extend(std::iter::repeat_n(1, rank.saturating_sub(2)));
        let aid = g.add_const(
            format!("{}.scale", node.name),
            HostTensor::f32(cshape.clone(), a),
        );
        let bid = g.add_const(format!("{}.shift", node.name), HostTensor::f32(cshape, b));
        let mid = g.add_value(format!("{}.scaled", node.name), DType::F32);
        g.values[mid].shape = g.values[x].shape.clone();
        g.values[mid].known = true;
        let mul = Node {
            name: format!("{}.mul", node.name),
            op: Op::Binary(Binary::Mul),
            inputs: vec![Some(x), Some(aid)],
            outputs: vec![mid],
        };
        let add = Node {
            name: format!("{}.add", node.name),
            op: Op::Binary(Binary::Add),
            inputs: vec![Some(mid), Some(bid)],
            outputs: vec![y],
        };
        g.nodes.splice(i..i + 1, [mul, add]);
        st.batchnorm_to_affine += 1;
        i += 2;
    }
    let _ = Arc::<HostTensor>::strong_count; // (HostTensor constants are shared via Arc in Value)
}

fn fusable_act(op: &Op) -> Option<Unary> {
    match op {
        Op::Unary(u @ (Unary::Relu | Unary::LeakyRelu(_) | Unary::Clip(..))) => Some(*u),
        _ => None,
    }
}

fn conv_epilogues(g: &mut Graph, st: &mut FuseStats) {
    loop {
        let uses = g.use_counts();
        let mut consumer = vec![None; g.values.len()];
        for (i, n) in g.nodes.iter().enumerate() {
            for v in n.inputs.iter().flatten() {
                consumer[*v] = Some(i);
            }
        }
        let mut changed = false;
        for ci in 0..g.nodes.len() {
            let Op::Conv { epi, .. } = g.nodes[ci].op else {
                continue;
            };
            if g.values[g.nodes[ci].outputs[0]].shape.len() != 4 {
                continue;
            }
            let y = g.nodes[ci].outputs[0];
            if !single_use(g, &uses, y) {
                continue;
            }
            let Some(ni) = consumer[y] else { continue };
            let next = g.nodes[ni].clone();
            if let (Some(act), None) = (fusable_act(&next.op), epi.act) {
                let conv = &mut g.nodes[ci];
                if let Op::Conv { epi, .. } = &mut conv.op {
                    epi.act = Some(act);
                }
                conv.outputs = next.outputs.clone();
                g.nodes.remove(ni);
                st.conv_activation += 1;
                changed = true;
                break;
            }
            if let (Op::Binary(Binary::Add), None) = (&next.op, epi.residual) {
                let other = if next.input(0) == Some(y) {
                    next.input(1)
                } else {
                    next.input(0)
                };
                let Some(r) = other else { continue };
                // Same shape only (no broadcast) and computed before the conv runs.
                if g.values[r].shape != g.values[y].shape || next.input(0) == next.input(1) {
                    continue;
                }
                let conv = &mut g.nodes[ci];
                if let Op::Conv { epi, .. } = &mut conv.op {
                    epi.residual = Some(epi.act.is_none());
                }
                conv.inputs.resize(3, None);
                conv.inputs.push(Some(r));
                conv.outputs = next.outputs.clone();
                // The residual must be available at the conv: move the conv to the add's slot.
                let node = g.nodes.remove(ci);
                g.nodes[ni - 1] = node;
                st.conv_residual += 1;
                changed = true;
                break;
            }
        }
        if !changed {
            break;
        }
    }
}
