//! Fusions, each a local pattern over nodes in topological order:
//! - BatchNormalization after a Conv with constant weights is folded into the weights and bias;
//!   any other BatchNormalization becomes a per-channel Mul + Add with constant operands;
//! - Conv -> Relu / LeakyRelu / Clip and Conv -> Add (residual) become one Conv with an
//!   epilogue (in either order: Conv -> Add -> Relu or Conv -> Relu -> Add).
//! - MatMul -> Add(bias) becomes one MatMul with a bias input;
//! - GridSample whose grid is a homography applied to the constant output cell centres
//!   (Transpose -> MatMul -> Slice/Clip/Slice -> Div -> Reshape, docs/model.md) becomes IpmWarp
//!   of (feature, homography); the grid chain is then dead unless read elsewhere;
//! - exact GELU as torch exports it below opset 20 (Div(x, sqrt 2) -> Erf -> Add(1) -> Mul(x)
//!   -> Mul(0.5), the two Muls in either order) becomes one Gelu;
//! - the multi-head attention core torch exports (Reshape -> Transpose of q, k, v -> MatMul ->
//!   Mul(scale) -> Softmax -> MatMul -> Transpose -> Reshape) becomes TokenAttention of the
//!   three [n, t, C] projections; also the forms transformers' SegFormer exports: the scale on q
//!   and k before the product, k^T through Reshape/Transpose/Reshape (dynamo), a no-op Reshape
//!   after the second MatMul, and k, v from a reduced sequence ([n, tk, C], efficient attention).
//! A pattern only fires when the intermediate value has no other reader and is not a graph
//! output (the grid chain excepted: it is only rerouted around, never rewritten).

use std::sync::Arc;

use crate::graph::ir::*;

#[derive(Debug, Default, Clone, Copy)]
pub struct FuseStats {
    pub batchnorm_into_conv: usize,
    pub batchnorm_to_affine: usize,
    pub conv_activation: usize,
    pub conv_residual: usize,
    pub matmul_bias: usize,
    pub ipm_warp: usize,
    pub token_attention: usize,
    pub gelu: usize,
}

/// Every fusion.
pub fn run(g: &mut Graph) -> FuseStats {
    run_with(g, true)
}

/// The local fusions, plus the two subgraph fusions (IpmWarp, TokenAttention) when `subgraphs`
/// (off only to measure or debug them).
pub fn run_with(g: &mut Graph, subgraphs: bool) -> FuseStats {
    let mut st = FuseStats::default();
    batchnorm(g, &mut st);
    gelu(g, &mut st);
    conv_epilogues(g, &mut st);
    matmul_bias(g, &mut st);
    if subgraphs {
        ipm_warp(g, &mut st);
        token_attention(g, &mut st);
    }
    st
}

/// Largest Clip lower bound still accepted as "keep z positive" (a guard, not a real clamp).
const MAX_Z_EPS: f32 = 1e-3;
/// How far the constant cell centres may be from the IpmWarp's own.
const CENTRE_TOL: f32 = 1e-6;

/// The node producing `v`, if it has op kind matching `f`.
fn producer<'a>(
    g: &'a Graph,
    prod: &std::collections::HashMap<ValueId, usize>,
    v: Option<ValueId>,
    f: impl Fn(&Op) -> bool,
) -> Option<&'a Node> {
    let n = &g.nodes[*prod.get(&v?)?];
    f(&n.op).then_some(n)
}

/// A Slice over the full rank-3 `p` keeping `lo..hi` of the last axis.
fn is_last_axis_slice(g: &Graph, n: &Node, p: ValueId, lo: i64, hi: i64) -> bool {
    let Op::Slice {
        starts,
        ends,
        steps,
        ..
    } = &n.op
    else {
        return false;
    };
    let s = g.shape(p);
    n.input(0) == Some(p)
        && s.len() == 3
        && starts == &[0, 0, lo]
        && ends == &[s[0] as i64, s[1] as i64, hi]
        && steps == &[1, 1, 1]
}

/// True when `c` is the [h * w, 3] table of normalized cell centres (x_j, y_i, 1), row-major,
/// that IpmWarp uses for an h x w output (align_corners = false).
fn is_cell_centres(c: &HostTensor, h: usize, w: usize) -> bool {
    if c.shape != [h * w, 3] || c.dtype() != DType::F32 {
        return false;
    }
    let d = c.as_f32();
    (0..h).all(|i| {
        (0..w).all(|j| {
            let r = &d[(i * w + j) * 3..(i * w + j) * 3 + 3];
            let x = (2 * j + 1) as f64 / w as f64 - 1.0;
            let y = (2 * i + 1) as f64 / h as f64 - 1.0;
            (r[0] as f64 - x).abs() <= CENTRE_TOL as f64
                && (r[1] as f64 - y).abs() <= CENTRE_TOL as f64
                && (r[2] - 1.0).abs() <= CENTRE_TOL
        })
    })
}

/// GridSample(feature, grid(H)) -> IpmWarp(feature, H); see docs/onnx.md for why the two agree.
fn ipm_warp(g: &mut Graph, st: &mut FuseStats) {
    let prod = g.producers();
    for gi in 0..g.nodes.len() {
        let Op::GridSample {
            mode,
            padding: GridPadding::Zeros,
            align_corners: false,
        } = g.nodes[gi].op
        else {
            continue;
        };
        if mode > 1 {
            continue; // bicubic: IpmWarp has no such mode here
        }
        let Some(h) = match_homography_grid(g, &prod, &g.nodes[gi]) else {
            continue;
        };
        let gs = g.shape(g.nodes[gi].input(1).unwrap_or(0)).to_vec();
        let node = &mut g.nodes[gi];
        node.op = Op::IpmWarp {
            out_h: gs[1],
            out_w: gs[2],
            nearest: mode == 1,
        };
        node.inputs[1] = Some(h);
        node.inputs.truncate(2);
        st.ipm_warp += 1;
    }
}

/// The homography value H when `gsn`'s grid is Reshape(Div(Slice(P, 0:2), Clip(Slice(P, 2:3),
/// eps)), [B, h, w, 2]) with P = MatMul(centres, Transpose(H, [0, 2, 1])).
fn match_homography_grid(
    g: &Graph,
    prod: &std::collections::HashMap<ValueId, usize>,
    gsn: &Node,
) -> Option<ValueId> {
    let feature = gsn.input(0)?;
    let grid = gsn.input(1)?;
    let gs = g.shape(grid);
    let fs = g.shape(feature);
    if gs.len() != 4 || gs[3] != 2 || fs.len() != 4 || fs[0] != gs[0] {
        return None;
    }
    let (b, h, w) = (gs[0], gs[1], gs[2]);
    let reshape = producer(g, prod, Some(grid), |o| matches!(o, Op::Reshape { .. }))?;
    let div = producer(g, prod, reshape.input(0), |o| {
        matches!(o, Op::Binary(Binary::Div))
    })?;
    if g.shape(div.outputs[0]) != [b, h * w, 2] {
        return None;
    }
    let clip = producer(g, prod, div.input(1), |o| match o {
        Op::Unary(Unary::Clip(lo, hi)) => *lo > 0.0 && *lo <= MAX_Z_EPS && *hi == f32::INFINITY,
        _ => false,
    })?;
    let zs = producer(g, prod, clip.input(0), |o| matches!(o, Op::Slice { .. }))?;
    let xys = producer(g, prod, div.input(0), |o| matches!(o, Op::Slice { .. }))?;
    let p = zs.input(0)?;
    if g.shape(p) != [b, h * w, 3]
        || !is_last_axis_slice(g, zs, p, 2, 3)
        || !is_last_axis_slice(g, xys, p, 0, 2)
    {
        return None;
    }
    let mm = producer(g, prod, Some(p), |o| matches!(o, Op::MatMul))?;
    if mm.inputs.len() != 2 || !is_cell_centres(g.konst(mm.input(0)?)?, h, w) {
        return None;
    }
    let tr = producer(
        g,
        prod,
        mm.input(1),
        |o| matches!(o, Op::Transpose { perm } if perm == &[0, 2, 1]),
    )?;
    let hv = tr.input(0)?;
    (g.shape(hv) == [b, 3, 3] && g.values[hv].dtype == DType::F32).then_some(hv)
}

/// The multi-head attention core -> TokenAttention(q, k, v).
fn token_attention(g: &mut Graph, st: &mut FuseStats) {
    let prod = g.producers();
    let uses = g.use_counts();
    for ri in 0..g.nodes.len() {
        if !matches!(g.nodes[ri].op, Op::Reshape { .. }) {
            continue;
        }
        let Some((qkv, heads, scale)) = match_attention(g, &prod, &uses, &g.nodes[ri]) else {
            continue;
        };
        let node = &mut g.nodes[ri];
        node.op = Op::TokenAttention { heads, scale };
        node.inputs = qkv.into_iter().map(Some).collect();
        st.token_attention += 1;
    }
}

/// The scalar f32 constant `v`, if it is one.
fn scalar(g: &Graph, v: Option<ValueId>) -> Option<f32> {
    v.and_then(|v| g.konst(v))
        .filter(|t| t.numel() == 1 && t.dtype() == DType::F32)
        .map(|t| t.as_f32()[0])
}

/// `v` = Mul(x, s) / Mul(s, x) / Div(x, s) with a scalar constant s, read once: (x, factor);
/// anything else: (v, 1).
fn strip_scale(
    g: &Graph,
    prod: &std::collections::HashMap<ValueId, usize>,
    uses: &[usize],
    v: Option<ValueId>,
) -> (Option<ValueId>, f32) {
    let Some(n) = producer(g, prod, v, |o| {
        matches!(o, Op::Binary(Binary::Mul | Binary::Div))
    }) else {
        return (v, 1.0);
    };
    if !single_use(g, uses, n.outputs[0]) {
        return (v, 1.0);
    }
    let div = matches!(n.op, Op::Binary(Binary::Div));
    match (scalar(g, n.input(0)), scalar(g, n.input(1))) {
        (_, Some(s)) if div && s != 0.0 => (n.input(0), 1.0 / s),
        (_, Some(s)) if !div => (n.input(0), s),
        (Some(s), None) if !div => (n.input(1), s),
        _ => (v, 1.0),
    }
}

/// ([q, k, v], heads, scale) when `out` = Reshape(Transpose(MatMul(Softmax(scale *
/// MatMul(Q, K)), V), [0,2,1,3]), [n, t, C]) with Q = Transpose(Reshape(q), [0,2,1,3]),
/// V likewise, K = k's heads transposed (see `split_kt`), the scale a scalar Mul/Div of the
/// scores or of Q and K, and every intermediate read once. k and v may have fewer tokens than q.
fn match_attention(
    g: &Graph,
    prod: &std::collections::HashMap<ValueId, usize>,
    uses: &[usize],
    out: &Node,
) -> Option<([ValueId; 3], usize, f32)> {
    let once = |n: &Node| single_use(g, uses, n.outputs[0]).then_some(());
    let perm = |p: &'static [usize]| move |o: &Op| matches!(o, Op::Transpose { perm } if perm == p);
    let os = g.shape(out.outputs[0]).to_vec();
    if os.len() != 3 {
        return None;
    }
    let t4 = producer(g, prod, out.input(0), perm(&[0, 2, 1, 3]))?;
    once(t4)?;
    let mut av_out = t4.input(0);
    // transformers' eager attention reshapes the product to its own shape (legacy export)
    if let Some(rs) = producer(g, prod, av_out, |o| matches!(o, Op::Reshape { .. })) {
        let x = rs.input(0)?;
        if g.shape(x) == g.shape(rs.outputs[0]) && single_use(g, uses, rs.outputs[0]) {
            av_out = Some(x);
        }
    }
    let av = producer(g, prod, av_out, |o| matches!(o, Op::MatMul))?;
    once(av)?;
    if av.inputs.len() != 2 {
        return None;
    }
    let sm = producer(g, prod, av.input(0), |o| matches!(o, Op::Softmax { .. }))?;
    once(sm)?;
    let Op::Softmax { axis, .. } = sm.op else {
        return None;
    };
    if axis != -1 && axis != 3 {
        return None;
    }
    let (scores, s_scores) = strip_scale(g, prod, uses, sm.input(0));
    let qk = producer(g, prod, scores, |o| matches!(o, Op::MatMul))?;
    once(qk)?;
    if qk.inputs.len() != 2 {
        return None;
    }
    let (qt, s_q) = strip_scale(g, prod, uses, qk.input(0));
    let (kt, s_k) = strip_scale(g, prod, uses, qk.input(1));
    // Each of q, v: Transpose(Reshape(x [n, t, C] -> [n, t, heads, d]), [0, 2, 1, 3]).
    let split = |v: Option<ValueId>| -> Option<(ValueId, usize)> {
        let tr = producer(g, prod, v, perm(&[0, 2, 1, 3]))?;
        once(tr)?;
        heads_of(g, prod, uses, tr.input(0))
    };
    let (q, hq) = split(qt)?;
    let (k, hk) = split_kt(g, prod, uses, kt)?;
    let (v, hv) = split(av.input(1))?;
    let (qs, ks) = (g.shape(q), g.shape(k));
    let fits = qs == os.as_slice()
        && ks.len() == 3
        && ks[0] == os[0]
        && ks[2] == os[2]
        && g.shape(v) == ks
        && hq == hk
        && hk == hv;
    fits.then_some(([q, k, v], hq, s_scores * s_q * s_k))
}

/// (x, heads) when `v` = Reshape(x [n, t, C] -> [n, t, heads, d]), read once, x f32.
fn heads_of(
    g: &Graph,
    prod: &std::collections::HashMap<ValueId, usize>,
    uses: &[usize],
    v: Option<ValueId>,
) -> Option<(ValueId, usize)> {
    let rs = producer(g, prod, v, |o| matches!(o, Op::Reshape { .. }))?;
    single_use(g, uses, rs.outputs[0]).then_some(())?;
    let x = rs.input(0)?;
    let (xs, rsh) = (g.shape(x), g.shape(rs.outputs[0]));
    (xs.len() == 3
        && rsh.len() == 4
        && rsh[..2] == xs[..2]
        && rsh[2] * rsh[3] == xs[2]
        && g.values[x].dtype == DType::F32)
        .then_some((x, rsh[2]))
}

/// (k, heads) when `v` is k's heads transposed to [n, heads, d, tk]: either
/// Transpose(Reshape(k), [0,2,3,1]) or, as the dynamo exporter writes k.transpose(-1, -2),
/// Reshape(Transpose(Reshape(Transpose(Reshape(k), [0,2,1,3]) -> [n heads, tk, d]), [0,2,1])
/// -> [n, heads, d, tk]).
fn split_kt(
    g: &Graph,
    prod: &std::collections::HashMap<ValueId, usize>,
    uses: &[usize],
    v: Option<ValueId>,
) -> Option<(ValueId, usize)> {
    let once = |n: &Node| single_use(g, uses, n.outputs[0]).then_some(());
    let perm = |p: &'static [usize]| move |o: &Op| matches!(o, Op::Transpose { perm } if perm == p);
    if let Some(tr) = producer(g, prod, v, perm(&[0, 2, 3, 1])) {
        once(tr)?;
        return heads_of(g, prod, uses, tr.input(0));
    }
    let r3 = producer(g, prod, v, |o| matches!(o, Op::Reshape { .. }))?;
    once(r3)?;
    let t2 = producer(g, prod, r3.input(0), perm(&[0, 2, 1]))?;
    once(t2)?;
    let r2 = producer(g, prod, t2.input(0), |o| matches!(o, Op::Reshape { .. }))?;
    once(r2)?;
    let t1 = producer(g, prod, r2.input(0), perm(&[0, 2, 1, 3]))?;
    once(t1)?;
    let (k, heads) = heads_of(g, prod, uses, t1.input(0))?;
    let s1 = g.shape(t1.outputs[0]); // [n, heads, tk, d]
    let (s2, s3) = (g.shape(r2.outputs[0]), g.shape(r3.outputs[0]));
    (s1.len() == 4 && s2 == [s1[0] * s1[1], s1[2], s1[3]] && s3 == [s1[0], s1[1], s1[3], s1[2]])
        .then_some((k, heads))
}

/// Exact GELU, x * 0.5 * (1 + erf(x / sqrt 2)), written out in five nodes -> Gelu(x).
fn gelu(g: &mut Graph, st: &mut FuseStats) {
    let near = |v: Option<f32>, want: f32| v.is_some_and(|v| (v - want).abs() <= 1e-5 * want);
    let prod = g.producers();
    let uses = g.use_counts();
    let mut consumer = vec![None; g.values.len()];
    for (i, n) in g.nodes.iter().enumerate() {
        for v in n.inputs.iter().flatten() {
            consumer[*v] = Some(i);
        }
    }
    // The single reader of `v` when it is a Binary `b` of `v` and something else: (node, other).
    let next = |v: ValueId, b: Binary| -> Option<(usize, Option<ValueId>)> {
        if !single_use(g, &uses, v) {
            return None;
        }
        let ni = consumer[v]?;
        let n = &g.nodes[ni];
        if n.op != Op::Binary(b) || n.input(0) == n.input(1) {
            return None;
        }
        Some((
            ni,
            if n.input(0) == Some(v) {
                n.input(1)
            } else {
                n.input(0)
            },
        ))
    };
    let mut rewrites = Vec::new();
    for e in &g.nodes {
        if e.op != Op::Unary(Unary::Erf) {
            continue;
        }
        // x / sqrt 2 (or x * (1 / sqrt 2))
        let Some(d) = producer(g, &prod, e.input(0), |o| {
            matches!(o, Op::Binary(Binary::Div | Binary::Mul))
        }) else {
            continue;
        };
        let want = if d.op == Op::Binary(Binary::Div) {
            std::f32::consts::SQRT_2
        } else {
            std::f32::consts::FRAC_1_SQRT_2
        };
        if !single_use(g, &uses, d.outputs[0]) || !near(scalar(g, d.input(1)), want) {
            continue;
        }
        let Some(x) = d.input(0) else { continue };
        let Some((ai, one)) = next(e.outputs[0], Binary::Add) else {
            continue;
        };
        if !near(scalar(g, one), 1.0) {
            continue;
        }
        // (1 + erf) * x * 0.5 with the two Muls in either order
        let Some((m1, o1)) = next(g.nodes[ai].outputs[0], Binary::Mul) else {
            continue;
        };
        let Some((m2, o2)) = next(g.nodes[m1].outputs[0], Binary::Mul) else {
            continue;
        };
        let half = |o: Option<ValueId>| near(scalar(g, o), 0.5);
        if (o1 == Some(x) && half(o2)) || (half(o1) && o2 == Some(x)) {
            rewrites.push((m2, x));
        }
    }
    for (m2, x) in rewrites {
        let n = &mut g.nodes[m2];
        n.op = Op::Unary(Unary::Gelu { tanh: false });
        n.inputs = vec![Some(x)];
        st.gelu += 1;
    }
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
