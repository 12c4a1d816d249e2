//! Fusions, each a rule of the rewriter (`graph::rewrite`): matched backwards from the node whose
//! outputs the fused node takes over, applied to a fixed point:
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
//!
//! Then the elementwise trees (`passes::fuse_elementwise`): chains of unary / binary nodes become
//! one generated kernel or join their producer's epilogue.
//!
//! A pattern only fires when the intermediate value has no other reader and is not a graph
//! output (the grid chain excepted: it is only rerouted around, never rewritten).

use crate::graph::ir::*;
use crate::graph::rewrite::{self, Rewriter, Rule};
use crate::ops::layout::{Slice, TransposeNode};
use crate::ops::view::View;
use crate::ops::warp::{Interp, IpmWarp, Padding};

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
    /// Elementwise trees fused into one generated kernel (`passes::fuse_elementwise`).
    pub elementwise: usize,
    /// Elementwise trees absorbed into a Conv / MatMul / Gemm epilogue (same pass).
    pub epilogue: usize,
}

/// Every fusion.
pub fn run(g: &mut Graph) -> FuseStats {
    run_with(g, true)
}

/// The local rules, in the order they are tried at a node.
const LOCAL: [Rule; 6] = [
    batchnorm_into_conv,
    batchnorm_to_affine,
    gelu,
    conv_activation,
    conv_residual,
    matmul_bias,
];
/// The subgraph rules.
const SUBGRAPH: [Rule; 2] = [ipm_warp, token_attention];

/// The local fusions, plus the two subgraph fusions (IpmWarp, TokenAttention) when `subgraphs`
/// (off only to measure or debug them).
pub fn run_with(g: &mut Graph, subgraphs: bool) -> FuseStats {
    let mut rules = LOCAL.to_vec();
    if subgraphs {
        rules.extend(SUBGRAPH);
    }
    let n = rewrite::run(g, &rules);
    // After the pattern rules, which match the nodes as exported.
    let (elementwise, epilogue) = super::fuse_elementwise::run(g);
    let at = |k: usize| n.get(k).copied().unwrap_or(0);
    FuseStats {
        batchnorm_into_conv: at(0),
        batchnorm_to_affine: at(1),
        gelu: at(2),
        conv_activation: at(3),
        conv_residual: at(4),
        matmul_bias: at(5),
        ipm_warp: at(6),
        token_attention: at(7),
        elementwise,
        epilogue,
    }
}

/// Largest Clip lower bound still accepted as "keep z positive" (a guard, not a real clamp).
const MAX_Z_EPS: f32 = 1e-3;
/// How far the constant cell centres may be from the IpmWarp's own.
const CENTRE_TOL: f32 = 1e-6;

fn is_reshape(o: &Op) -> bool {
    matches!(o, Op::View(View::Reshape { .. }))
}
fn is_matmul(o: &Op) -> bool {
    matches!(o, Op::MatMul(_))
}
fn is_slice(o: &Op) -> bool {
    matches!(o, Op::Slice(_))
}
fn is_binary(o: &Op, b: Binary) -> bool {
    *o == Op::Binary(b)
}
fn transpose(p: &'static [usize]) -> impl Fn(&Op) -> bool {
    move |o| matches!(o, Op::Transpose(TransposeNode { perm }) if perm == p)
}

/// The two operands of a binary node, each way round: (this, other).
fn operands(n: &Node) -> [(Option<ValueId>, Option<ValueId>); 2] {
    [(n.input(0), n.input(1)), (n.input(1), n.input(0))]
}

/// GridSample(feature, grid(H)) -> IpmWarp(feature, H); see docs/onnx.md for why the two agree.
fn ipm_warp(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::GridSample(gs) = n.op else {
        return false;
    };
    if gs.padding != Padding::Zeros || gs.align_corners || gs.mode == Interp::Bicubic {
        return false; // IpmWarp has no such mode here
    }
    let Some(h) = match_homography_grid(rw, n) else {
        return false;
    };
    let (feature, grid) = (n.input(0), rw.shape(n.input(1).unwrap_or(0)).to_vec());
    let op = IpmWarp {
        out_h: grid[1],
        out_w: grid[2],
        mode: gs.mode,
        padding: Padding::Zeros,
        align_corners: false,
    };
    rw.replace(root, Op::IpmWarp(op), vec![feature, Some(h)]);
    true
}

/// The multi-head attention core -> TokenAttention(q, k, v).
fn token_attention(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    if !is_reshape(&n.op) {
        return false;
    }
    let Some((qkv, heads, scale)) = match_attention(rw, n) else {
        return false;
    };
    let op = crate::ops::token_attention::TokenAttention { heads, scale };
    rw.replace(
        root,
        Op::TokenAttention(op),
        qkv.into_iter().map(Some).collect(),
    );
    true
}

/// Exact GELU, x * 0.5 * (1 + erf(x / sqrt 2)), written out in five nodes -> Gelu(x); the root
/// is the last Mul (the two Muls in either order).
fn gelu(rw: &mut Rewriter, root: usize) -> bool {
    let near = |v: Option<f32>, want: f32| v.is_some_and(|v| (v - want).abs() <= 1e-5 * want);
    let distinct = |n: &Node| n.input(0) != n.input(1);
    let n = rw.node(root);
    if !is_binary(&n.op, Binary::Mul) || !distinct(n) {
        return false;
    }
    let mul = |o: &Op| is_binary(o, Binary::Mul);
    let mut found = None;
    for (m1v, o2) in operands(n) {
        let Some(m1) = rw.sole_producer(m1v, mul).filter(|m| distinct(m)) else {
            continue;
        };
        for (av, o1) in operands(m1) {
            let add = |o: &Op| is_binary(o, Binary::Add);
            let Some(add) = rw.sole_producer(av, add).filter(|m| distinct(m)) else {
                continue;
            };
            for (ev, one) in operands(add) {
                let Some(erf) = rw.sole_producer(ev, |o| *o == Op::Unary(Unary::Erf)) else {
                    continue;
                };
                // x / sqrt 2 (or x * (1 / sqrt 2))
                let Some(d) = rw.sole_producer(erf.input(0), |o| {
                    is_binary(o, Binary::Div) || is_binary(o, Binary::Mul)
                }) else {
                    continue;
                };
                let want = if is_binary(&d.op, Binary::Div) {
                    std::f32::consts::SQRT_2
                } else {
                    std::f32::consts::FRAC_1_SQRT_2
                };
                let x = d.input(0);
                let half = |o: Option<ValueId>| near(rw.scalar(o), 0.5);
                if near(rw.scalar(d.input(1)), want)
                    && near(rw.scalar(one), 1.0)
                    && ((o1 == x && half(o2)) || (half(o1) && o2 == x))
                {
                    found = x;
                }
            }
        }
    }
    let Some(x) = found else { return false };
    rw.replace(root, Op::Unary(Unary::Gelu), vec![Some(x)]);
    true
}

/// MatMul -> Add(bias broadcastable to the product) becomes one MatMul with a bias input.
fn matmul_bias(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    if !is_binary(&n.op, Binary::Add) || n.input(0) == n.input(1) {
        return false;
    }
    for (y, bias) in operands(n) {
        let Some(mm) = rw.sole_producer(y, is_matmul) else {
            continue;
        };
        let Some(b) = bias else { continue };
        let ys = rw.shape(mm.outputs[0]);
        if mm.inputs.len() != 2
            || crate::ops::node::broadcast(rw.shape(b), ys).as_deref() != Some(ys)
        {
            continue;
        }
        let (op, mut inputs) = (mm.op.clone(), mm.inputs.clone());
        inputs.push(bias);
        rw.replace(root, op, inputs);
        return true;
    }
    false
}

/// The per-channel scale and shift of a BatchNormalization with constant statistics.
fn batchnorm_affine(rw: &Rewriter, n: &Node) -> Option<(Vec<f32>, Vec<f32>)> {
    let Op::BatchNorm(bn) = n.op else { return None };
    let p: Vec<Vec<f32>> = (1..5)
        .map(|k| n.input(k).and_then(|v| rw.konst(v)).map(|t| t.as_f32()))
        .collect::<Option<_>>()?; // non-constant statistics: left for validation to report
    let (scale, bias, mean, var) = (&p[0], &p[1], &p[2], &p[3]);
    let a: Vec<f32> = (0..scale.len())
        .map(|c| scale[c] / (var[c] + bn.epsilon).sqrt())
        .collect();
    let b: Vec<f32> = (0..scale.len()).map(|c| bias[c] - mean[c] * a[c]).collect();
    Some((a, b))
}

/// BatchNormalization after a Conv (no epilogue yet) with constant weights and bias: folded
/// into the weights and bias.
fn batchnorm_into_conv(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Some((a, b)) = batchnorm_affine(rw, n) else {
        return false;
    };
    let plain = |o: &Op| matches!(o, Op::Conv(c) if c.epilogue == Epilogue::none());
    let Some(conv) = rw.sole_producer(n.input(0), plain) else {
        return false;
    };
    let Some(w) = conv.input(1).and_then(|v| rw.konst(v)) else {
        return false;
    };
    let cb = match conv.input(2) {
        None => None,
        Some(v) => match rw.konst(v) {
            Some(t) => Some(t.as_f32()),
            None => return false,
        },
    };
    let cout = w.shape[0];
    if cout != a.len() {
        return false;
    }
    let per = (w.numel() / cout.max(1)).max(1);
    let mut wd = w.as_f32();
    for (k, v) in wd.iter_mut().enumerate() {
        *v *= a[k / per];
    }
    let cb = cb.unwrap_or_else(|| vec![0.0; cout]);
    let nb: Vec<f32> = (0..cout).map(|c| cb[c] * a[c] + b[c]).collect();
    let (wshape, name, op, x) = (
        w.shape.clone(),
        conv.name.clone(),
        conv.op.clone(),
        conv.input(0),
    );
    let wid = rw.add_const(
        format!("{name}.bn_folded_weight"),
        HostTensor::f32(wshape, wd),
    );
    let bid = rw.add_const(
        format!("{name}.bn_folded_bias"),
        HostTensor::f32(vec![cout], nb),
    );
    rw.replace(root, op, vec![x, Some(wid), Some(bid)]);
    true
}

/// Any other BatchNormalization with constant statistics: a per-channel Mul + Add with
/// constant operands shaped [C, 1, ...].
fn batchnorm_to_affine(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Some((a, b)) = batchnorm_affine(rw, n) else {
        return false;
    };
    let (name, x, y) = (n.name.clone(), n.input(0), n.outputs[0]);
    let xs = rw.shape(x.unwrap_or(0)).to_vec();
    let mut cshape = vec![a.len()];
    cshape.extend(std::iter::repeat_n(1, xs.len().saturating_sub(2)));
    let aid = rw.add_const(format!("{name}.scale"), HostTensor::f32(cshape.clone(), a));
    let bid = rw.add_const(format!("{name}.shift"), HostTensor::f32(cshape, b));
    let mid = rw.add_value(format!("{name}.scaled"), xs);
    let mul = Node {
        name: format!("{name}.mul"),
        op: Op::Binary(Binary::Mul),
        inputs: vec![x, Some(aid)],
        outputs: vec![mid],
    };
    let add = Node {
        name: format!("{name}.add"),
        op: Op::Binary(Binary::Add),
        inputs: vec![Some(mid), Some(bid)],
        outputs: vec![y],
    };
    rw.replace_with(root, vec![mul], add);
    true
}

/// The 4-D Conv producing `v`, read only by its reader.
fn conv_feeding<'a>(rw: &'a Rewriter, v: Option<ValueId>) -> Option<&'a Node> {
    rw.sole_producer(v, |o| matches!(o, Op::Conv(_)))
        .filter(|c| rw.shape(c.outputs[0]).len() == 4)
}

/// Conv -> Relu / LeakyRelu / Clip: the activation joins the conv's epilogue.
fn conv_activation(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::Unary(act) = n.op else { return false };
    if !act.fuses_into_epilogue() {
        return false;
    }
    let Some(conv) = conv_feeding(rw, n.input(0)) else {
        return false;
    };
    let Op::Conv(mut c) = conv.op.clone() else {
        return false;
    };
    if c.epilogue.activation.is_some() {
        return false;
    }
    c.epilogue.activation = Some(act);
    let inputs = conv.inputs.clone();
    rw.replace(root, Op::Conv(c), inputs);
    true
}

/// Conv -> Add(same-shape r) or Conv -> Relu -> Add(r): the add joins the conv's epilogue (r
/// is computed before the fused conv runs: it takes the Add's place). Of two convs, the one
/// earlier in the order takes the add.
fn conv_residual(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    if !is_binary(&n.op, Binary::Add) || n.input(0) == n.input(1) {
        return false;
    }
    let mut best: Option<(&Node, ValueId)> = None;
    for (y, r) in operands(n) {
        let (Some(conv), Some(r)) = (conv_feeding(rw, y), r) else {
            continue;
        };
        let fits = matches!(&conv.op, Op::Conv(c) if c.epilogue.residual.is_none())
            && rw.shape(r) == rw.shape(conv.outputs[0]);
        let earlier = |b: &Node| rw.position(conv.outputs[0]) < rw.position(b.outputs[0]);
        if fits && best.is_none_or(|(b, _)| earlier(b)) {
            best = Some((conv, r));
        }
    }
    let Some((conv, r)) = best else { return false };
    let Op::Conv(mut c) = conv.op.clone() else {
        return false;
    };
    c.epilogue.residual = Some(if c.epilogue.activation.is_none() {
        Residual::BeforeActivation
    } else {
        Residual::AfterActivation
    });
    let mut inputs = conv.inputs.clone();
    inputs.resize(3, None);
    inputs.push(Some(r));
    rw.replace(root, Op::Conv(c), inputs);
    true
}

/// A Slice over the full rank-3 `p` keeping `lo..hi` of the last axis.
fn is_last_axis_slice(rw: &Rewriter, n: &Node, p: ValueId, lo: i64, hi: i64) -> bool {
    let Op::Slice(Slice {
        starts,
        ends,
        steps,
        ..
    }) = &n.op
    else {
        return false;
    };
    let s = rw.shape(p);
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

/// The homography value H when `gsn`'s grid is Reshape(Div(Slice(P, 0:2), Clip(Slice(P, 2:3),
/// eps)), [B, h, w, 2]) with P = MatMul(centres, Transpose(H, [0, 2, 1])).
fn match_homography_grid(rw: &Rewriter, gsn: &Node) -> Option<ValueId> {
    let feature = gsn.input(0)?;
    let grid = gsn.input(1)?;
    let gs = rw.shape(grid);
    let fs = rw.shape(feature);
    if gs.len() != 4 || gs[3] != 2 || fs.len() != 4 || fs[0] != gs[0] {
        return None;
    }
    let (b, h, w) = (gs[0], gs[1], gs[2]);
    let reshape = rw.producer(Some(grid), is_reshape)?;
    let div = rw.producer(reshape.input(0), |o| is_binary(o, Binary::Div))?;
    if rw.shape(div.outputs[0]) != [b, h * w, 2] {
        return None;
    }
    let clip = rw.producer(div.input(1), |o| match o {
        Op::Unary(Unary::Clip { min, max }) => {
            *min > 0.0 && *min <= MAX_Z_EPS && *max == f32::INFINITY
        }
        _ => false,
    })?;
    let zs = rw.producer(clip.input(0), is_slice)?;
    let xys = rw.producer(div.input(0), is_slice)?;
    let p = zs.input(0)?;
    if rw.shape(p) != [b, h * w, 3]
        || !is_last_axis_slice(rw, zs, p, 2, 3)
        || !is_last_axis_slice(rw, xys, p, 0, 2)
    {
        return None;
    }
    let mm = rw.producer(Some(p), is_matmul)?;
    if mm.inputs.len() != 2 || !is_cell_centres(rw.konst(mm.input(0)?)?, h, w) {
        return None;
    }
    let tr = rw.producer(mm.input(1), transpose(&[0, 2, 1]))?;
    let hv = tr.input(0)?;
    (rw.shape(hv) == [b, 3, 3] && rw.graph().values[hv].dtype == DType::F32).then_some(hv)
}

/// `v` = Mul(x, s) / Mul(s, x) / Div(x, s) with a scalar constant s, read once: (x, factor);
/// anything else: (v, 1).
fn strip_scale(rw: &Rewriter, v: Option<ValueId>) -> (Option<ValueId>, f32) {
    let Some(n) = rw.producer(v, |o| {
        is_binary(o, Binary::Mul) || is_binary(o, Binary::Div)
    }) else {
        return (v, 1.0);
    };
    if !rw.single_use(n.outputs[0]) {
        return (v, 1.0);
    }
    let div = is_binary(&n.op, Binary::Div);
    match (rw.scalar(n.input(0)), rw.scalar(n.input(1))) {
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
fn match_attention(rw: &Rewriter, out: &Node) -> Option<([ValueId; 3], usize, f32)> {
    let once = |n: &Node| rw.single_use(n.outputs[0]).then_some(());
    let os = rw.shape(out.outputs[0]).to_vec();
    if os.len() != 3 {
        return None;
    }
    let t4 = rw.producer(out.input(0), transpose(&[0, 2, 1, 3]))?;
    once(t4)?;
    let mut av_out = t4.input(0);
    // transformers' eager attention reshapes the product to its own shape (legacy export)
    if let Some(rs) = rw.producer(av_out, is_reshape) {
        let x = rs.input(0)?;
        if rw.shape(x) == rw.shape(rs.outputs[0]) && rw.single_use(rs.outputs[0]) {
            av_out = Some(x);
        }
    }
    let av = rw.producer(av_out, is_matmul)?;
    once(av)?;
    if av.inputs.len() != 2 {
        return None;
    }
    let sm = rw.producer(av.input(0), |o| matches!(o, Op::Softmax(_)))?;
    once(sm)?;
    let Op::Softmax(softmax) = sm.op else {
        return None;
    };
    if (softmax.axis != -1 && softmax.axis != 3) || softmax.log {
        return None;
    }
    let (scores, s_scores) = strip_scale(rw, sm.input(0));
    let qk = rw.producer(scores, is_matmul)?;
    once(qk)?;
    if qk.inputs.len() != 2 {
        return None;
    }
    let (qt, s_q) = strip_scale(rw, qk.input(0));
    let (kt, s_k) = strip_scale(rw, qk.input(1));
    // Each of q, v: Transpose(Reshape(x [n, t, C] -> [n, t, heads, d]), [0, 2, 1, 3]).
    let split = |v: Option<ValueId>| -> Option<(ValueId, usize)> {
        let tr = rw.producer(v, transpose(&[0, 2, 1, 3]))?;
        once(tr)?;
        heads_of(rw, tr.input(0))
    };
    let (q, hq) = split(qt)?;
    let (k, hk) = split_kt(rw, kt)?;
    let (v, hv) = split(av.input(1))?;
    let (qs, ks) = (rw.shape(q), rw.shape(k));
    let fits = qs == os.as_slice()
        && ks.len() == 3
        && ks[0] == os[0]
        && ks[2] == os[2]
        && rw.shape(v) == ks
        && hq == hk
        && hk == hv;
    fits.then_some(([q, k, v], hq, s_scores * s_q * s_k))
}

/// (x, heads) when `v` = Reshape(x [n, t, C] -> [n, t, heads, d]), read once, x f32.
fn heads_of(rw: &Rewriter, v: Option<ValueId>) -> Option<(ValueId, usize)> {
    let rs = rw.producer(v, is_reshape)?;
    rw.single_use(rs.outputs[0]).then_some(())?;
    let x = rs.input(0)?;
    let (xs, rsh) = (rw.shape(x), rw.shape(rs.outputs[0]));
    (xs.len() == 3
        && rsh.len() == 4
        && rsh[..2] == xs[..2]
        && rsh[2] * rsh[3] == xs[2]
        && rw.graph().values[x].dtype == DType::F32)
        .then_some((x, rsh[2]))
}

/// (k, heads) when `v` is k's heads transposed to [n, heads, d, tk]: either
/// Transpose(Reshape(k), [0,2,3,1]) or, as the dynamo exporter writes k.transpose(-1, -2),
/// Reshape(Transpose(Reshape(Transpose(Reshape(k), [0,2,1,3]) -> [n heads, tk, d]), [0,2,1])
/// -> [n, heads, d, tk]).
fn split_kt(rw: &Rewriter, v: Option<ValueId>) -> Option<(ValueId, usize)> {
    let once = |n: &Node| rw.single_use(n.outputs[0]).then_some(());
    if let Some(tr) = rw.producer(v, transpose(&[0, 2, 3, 1])) {
        once(tr)?;
        return heads_of(rw, tr.input(0));
    }
    let r3 = rw.producer(v, is_reshape)?;
    once(r3)?;
    let t2 = rw.producer(r3.input(0), transpose(&[0, 2, 1]))?;
    once(t2)?;
    let r2 = rw.producer(t2.input(0), is_reshape)?;
    once(r2)?;
    let t1 = rw.producer(r2.input(0), transpose(&[0, 2, 1, 3]))?;
    once(t1)?;
    let (k, heads) = heads_of(rw, t1.input(0))?;
    let s1 = rw.shape(t1.outputs[0]); // [n, heads, tk, d]
    let (s2, s3) = (rw.shape(r2.outputs[0]), rw.shape(r3.outputs[0]));
    (s1.len() == 4 && s2 == [s1[0] * s1[1], s1[2], s1[3]] && s3 == [s1[0], s1[1], s1[3], s1[2]])
        .then_some((k, heads))
}
