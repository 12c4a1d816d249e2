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
//! - GridSample on a constant grid (any grid) becomes TableWarp on taps and weights computed
//!   once here (bilinear, nearest; every padding; either align_corners);
//! - exact GELU as torch exports it below opset 20 (Div(x, sqrt 2) -> Erf -> Add(1) -> Mul(x)
//!   -> Mul(0.5), the two Muls in either order) becomes one Gelu;
//! - attention, after canonicalisation (`passes::canonicalize`: the scales of q and k moved onto
//!   the scores, Gathers of a packed tensor made Slices): MatMul(Softmax(MatMul(q, k^T) [* s]
//!   [+ constant bias ...] [Reshape ...]), v) becomes one TokenAttention reading q, k, v as
//!   strided views of the tensors they were cut from (the views traced back through Reshape,
//!   Transpose, Squeeze / Unsqueeze and Slice), the constant addends (relative position bias,
//!   shift masks, attention masks) summed into one bias table; a Transpose after it (keeping
//!   the head dim last) becomes the kernel's output layout. One rule for torch's
//!   multi-head attention, scaled_dot_product_attention (both exporters), torchvision and timm
//!   window attention, SegFormer's efficient attention (k, v from a reduced sequence).
//!
//! Then the elementwise trees (`passes::fuse_elementwise`): chains of unary / binary nodes become
//! one generated kernel or join their producer's epilogue.
//!
//! A pattern only fires when the intermediate value has no other reader and is not a graph
//! output (the grid chain excepted: it is only rerouted around, never rewritten).

use crate::graph::ir::*;
use crate::graph::passes::canonicalize::{self, CanonStats};
use crate::graph::rewrite::{self, Rewriter, Rule};
use crate::ops::layout::{Slice, TransposeNode};
use crate::ops::token_attention::{Operand, Strided, TokenAttention};
use crate::ops::view::View;
use crate::ops::warp::{Interp, IpmWarp, Padding, TableWarp};

#[derive(Debug, Default, Clone, Copy)]
pub struct FuseStats {
    pub batchnorm_into_conv: usize,
    pub batchnorm_to_affine: usize,
    pub conv_activation: usize,
    pub conv_residual: usize,
    pub matmul_bias: usize,
    pub ipm_warp: usize,
    pub token_attention: usize,
    /// Transposes of an attention output written by the attention kernel itself.
    pub attention_output_layout: usize,
    pub gelu: usize,
    /// Elementwise trees fused into one generated kernel (`passes::fuse_elementwise`).
    pub elementwise: usize,
    /// Elementwise trees absorbed into a Conv / MatMul / Gemm epilogue (same pass).
    pub epilogue: usize,
    /// GridSamples on a constant grid made TableWarps.
    pub grid_table: usize,
    /// What canonicalisation (run first) did.
    pub canonical: CanonStats,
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
const SUBGRAPH: [Rule; 4] = [
    ipm_warp,
    token_attention,
    attention_output_layout,
    grid_table,
];

/// The local fusions, plus the two subgraph fusions (IpmWarp, TokenAttention) when `subgraphs`
/// (off only to measure or debug them).
pub fn run_with(g: &mut Graph, subgraphs: bool) -> FuseStats {
    let canonical = canonicalize::run(g);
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
        attention_output_layout: at(8),
        grid_table: at(9),
        canonical,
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

/// GridSample(x, constant grid) -> TableWarp(x, table): the taps and weights of every output
/// cell computed here, once, instead of on every run (any grid, not only a homography's;
/// bicubic stays a GridSample).
fn grid_table(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::GridSample(gs) = n.op else {
        return false;
    };
    let (x, Some(g)) = (n.input(0), n.input(1)) else {
        return false;
    };
    let Some(grid) = rw.konst(g).filter(|t| t.dtype() == DType::F32) else {
        return false;
    };
    let (xs, gshape) = (rw.shape(x.unwrap_or(0)), grid.shape.clone());
    if xs.len() != 4 || gshape.len() != 4 {
        return false;
    }
    let Some(table) = gs.sampling_table(&grid.as_f32(), xs[2], xs[3]) else {
        return false;
    };
    let name = format!("{}.table", n.name);
    let shape = vec![gshape[0], gshape[1], gshape[2], 8];
    let t = rw.add_const(name, HostTensor::f32(shape, table));
    rw.replace(root, Op::TableWarp(TableWarp), vec![x, Some(t)]);
    true
}

/// The attention core -> TokenAttention; the root is the product with v.
fn token_attention(rw: &mut Rewriter, root: usize) -> bool {
    let Some((op, mut inputs, bias)) = match_attention(rw, rw.node(root)) else {
        return false;
    };
    if let Some(b) = bias {
        let name = format!("{}.attention_bias", rw.node(root).name);
        inputs.push(Some(rw.add_const(name, b)));
    }
    rw.replace(root, Op::TokenAttention(op), inputs);
    true
}

/// Transpose(TokenAttention, perm keeping the head dim last), the attention read only there ->
/// TokenAttention writing the transposed layout itself (the Transpose's copy disappears).
fn attention_output_layout(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::Transpose(TransposeNode { perm }) = &n.op else {
        return false;
    };
    let attn = |o: &Op| matches!(o, Op::TokenAttention(a) if a.strided.is_some());
    let Some(a) = rw.sole_producer(n.input(0), attn) else {
        return false;
    };
    let Op::TokenAttention(mut op) = a.op.clone() else {
        return false;
    };
    let r = perm.len();
    let Some(s) = op.strided.as_mut().filter(|s| s.out_shape.len() == r) else {
        return false;
    };
    if perm[r - 1] != r - 1 {
        return false; // the kernel writes head slices contiguously
    }
    let y = rw.shape(n.outputs[0]).to_vec();
    let ys: Vec<usize> = contiguous(&y).iter().map(|d| d.1 as usize).collect();
    // axis a of the attention's output moves to axis j of y where perm[j] == a
    let mut stride = vec![0; r];
    for (j, &a) in perm.iter().enumerate() {
        stride[a] = ys[j];
    }
    s.out = Operand {
        off: 0,
        lead: stride[..r - 2].to_vec(),
        tok: stride[r - 2],
    };
    s.out_shape = y;
    let inputs = a.inputs.clone();
    rw.replace(root, Op::TokenAttention(op), inputs);
    true
}

/// A strided view of `base`: element index -> off + sum idx_j dims[j].1 (dims: (size, stride)).
struct Traced {
    base: ValueId,
    off: i64,
    dims: Vec<(usize, i64)>,
}

fn contiguous(shape: &[usize]) -> Vec<(usize, i64)> {
    let mut dims = vec![(0, 1); shape.len()];
    let mut s = 1i64;
    for (d, &n) in dims.iter_mut().zip(shape).rev() {
        *d = (n, s);
        s *= n as i64;
    }
    dims
}

/// `dims` reshaped to `new` without copying, where a view can (torch's `view` rule: each run
/// of old dims that is one contiguous chunk splits or merges freely).
fn view_reshape(dims: &[(usize, i64)], new: &[usize]) -> Option<Vec<(usize, i64)>> {
    let numel: usize = dims.iter().map(|d| d.0).product();
    if numel == 0 || numel != new.iter().product::<usize>() {
        return None;
    }
    let mut out: Vec<(usize, i64)> = new.iter().map(|&n| (n, 0)).collect();
    let mut vd = new.len() as isize - 1;
    let mut base = dims.last().map_or(1, |d| d.1);
    let (mut tn, mut vn) = (1usize, 1usize);
    for td in (0..dims.len()).rev() {
        tn *= dims[td].0;
        if td == 0 || (dims[td - 1].0 != 1 && dims[td - 1].1 != tn as i64 * base) {
            while vd >= 0 && (vn < tn || new[vd as usize] == 1) {
                out[vd as usize].1 = vn as i64 * base;
                vn *= new[vd as usize];
                vd -= 1;
            }
            if vn != tn {
                return None;
            }
            if td > 0 {
                base = dims[td - 1].1;
                tn = 1;
                vn = 1;
            }
        }
    }
    (vd == -1).then_some(out)
}

/// `v` as a strided view of the first value above it that no view op, Transpose or Slice made
/// (those are what exporters write between a projection and the heads).
fn trace(rw: &Rewriter, v: ValueId) -> Traced {
    let layout = |o: &Op| matches!(o, Op::View(_) | Op::Transpose(_) | Op::Slice(_));
    let mut chain = Vec::new();
    let mut cur = v;
    while let Some(n) = rw.producer(Some(cur), layout) {
        let Some(x) = n.input(0) else { break };
        chain.push(n);
        cur = x;
    }
    let mut t = Traced {
        base: cur,
        off: 0,
        dims: contiguous(rw.shape(cur)),
    };
    for n in chain.into_iter().rev() {
        let y = n.outputs[0];
        let next = match &n.op {
            Op::View(_) => view_reshape(&t.dims, rw.shape(y)),
            Op::Transpose(TransposeNode { perm }) => {
                Some(perm.iter().map(|&p| t.dims[p]).collect())
            }
            Op::Slice(Slice { starts, steps, .. }) if steps.iter().all(|&s| s > 0) => {
                t.off += starts
                    .iter()
                    .zip(&t.dims)
                    .map(|(&s, d)| s * d.1)
                    .sum::<i64>();
                let ys = rw.shape(y);
                Some(
                    (0..ys.len())
                        .map(|j| (ys[j], t.dims[j].1 * steps[j]))
                        .collect(),
                )
            }
            _ => None,
        };
        t = match next {
            Some(dims) => Traced { dims, ..t },
            None => Traced {
                base: y,
                off: 0,
                dims: contiguous(rw.shape(y)),
            },
        };
    }
    t
}

/// One matrix operand of the attention as an `Operand`: its lead dims broadcast to `lead`, the
/// row axis (`tok_axis` from the end: 2 for q and v, 1 for k^T) the token axis, the other
/// matrix axis the head dim, which must be contiguous.
fn operand(
    rw: &Rewriter,
    v: ValueId,
    lead: &[usize],
    tok_axis: usize,
) -> Option<(ValueId, Operand)> {
    let t = trace(rw, v);
    let r = t.dims.len();
    if r < 2 || r - 2 > lead.len() || t.off < 0 || rw.graph().values[t.base].dtype != DType::F32 {
        return None;
    }
    let (tok, dim) = (t.dims[r - tok_axis], t.dims[r + tok_axis - 3]);
    if dim.1 != 1 || tok.1 < 0 {
        return None;
    }
    let pad = lead.len() - (r - 2);
    let mut strides = vec![0; lead.len()];
    for (j, &(n, s)) in t.dims[..r - 2].iter().enumerate() {
        if n == lead[pad + j] {
            strides[pad + j] = if n == 1 { 0 } else { usize::try_from(s).ok()? };
        } else if n != 1 {
            return None;
        }
    }
    let op = Operand {
        off: t.off as usize,
        lead: strides,
        tok: tok.1 as usize,
    };
    Some((t.base, op))
}

/// What lies between the scores and the softmax, in order.
enum ScoreStep {
    Scale(f32),
    Add(ValueId),
    Reshape(Vec<usize>),
}

/// `c` broadcast (numpy rules) to `shape`, row-major.
fn broadcast_to(c: &HostTensor, shape: &[usize]) -> Option<Vec<f32>> {
    let cs = &c.shape;
    if crate::ops::node::broadcast(cs, shape).as_deref() != Some(shape) {
        return None;
    }
    let d = c.as_f32();
    let pad = shape.len() - cs.len();
    let cstr = contiguous(cs);
    let n: usize = shape.iter().product();
    Some(
        (0..n)
            .map(|mut i| {
                let mut at = 0;
                for j in (0..shape.len()).rev() {
                    let idx = i % shape[j];
                    i /= shape[j];
                    if j >= pad && cs[j - pad] != 1 {
                        at += idx * cstr[j - pad].1 as usize;
                    }
                }
                d[at]
            })
            .collect(),
    )
}

/// The smallest period p (dividing `rows`) with row l of `b` equal to row l % p.
fn period(b: &[f32], rows: usize) -> usize {
    let per = b.len() / rows;
    (1..=rows)
        .filter(|p| rows % p == 0)
        .find(|&p| {
            (p..rows).all(|l| b[l * per..(l + 1) * per] == b[(l % p) * per..(l % p + 1) * per])
        })
        .unwrap_or(rows)
}

/// (op, [q, k, v] bases, bias table) when `av` = MatMul(Softmax(scores), v) with scores =
/// MatMul(q, k^T) [+ constant] followed by scalar Muls, constant Adds and Reshapes (each read
/// once) that end in the product's own shape, q, k^T and v views with the head dim contiguous.
fn match_attention(
    rw: &Rewriter,
    av: &Node,
) -> Option<(TokenAttention, Vec<Option<ValueId>>, Option<HostTensor>)> {
    let plain = |n: &Node| matches!(&n.op, Op::MatMul(m) if m.epilogue == Epilogue::none());
    if !plain(av) || av.inputs.len() != 2 {
        return None;
    }
    let sm = rw.sole_producer(av.input(0), |o| matches!(o, Op::Softmax(s) if !s.log))?;
    let Op::Softmax(softmax) = sm.op else {
        return None;
    };
    let ss = rw.shape(sm.outputs[0]).to_vec();
    let r = ss.len();
    if r < 2 || (softmax.axis != -1 && softmax.axis != r as i64 - 1) {
        return None;
    }
    let mut steps = Vec::new();
    let mut cur = sm.input(0);
    let qk = loop {
        let p = rw.sole_producer(cur, |_| true)?;
        let konst = |v: Option<ValueId>| v.and_then(|v| rw.konst(v).map(|_| v));
        match &p.op {
            Op::MatMul(_) if plain(p) => break p,
            Op::View(_) => {
                steps.push(ScoreStep::Reshape(rw.shape(p.outputs[0]).to_vec()));
                cur = p.input(0);
            }
            Op::Binary(b @ (Binary::Mul | Binary::Div)) => {
                let same =
                    |x: Option<ValueId>| x.is_some_and(|x| rw.shape(x) == rw.shape(p.outputs[0]));
                let (x, s) = match (rw.scalar(p.input(0)), rw.scalar(p.input(1))) {
                    (_, Some(s)) if same(p.input(0)) => (p.input(0), s),
                    (Some(s), None) if *b == Binary::Mul && same(p.input(1)) => (p.input(1), s),
                    _ => return None,
                };
                let s = if *b == Binary::Div { 1.0 / s } else { s };
                steps.push(ScoreStep::Scale(s));
                cur = x;
            }
            Op::Binary(Binary::Add) => {
                let (x, c) = match (konst(p.input(0)), konst(p.input(1))) {
                    (None, Some(c)) => (p.input(0), c),
                    (Some(c), None) => (p.input(1), c),
                    _ => return None,
                };
                steps.push(ScoreStep::Add(c));
                cur = x;
            }
            _ => return None,
        }
    };
    if qk.inputs.len() == 3 {
        steps.push(ScoreStep::Add(
            qk.input(2).filter(|&v| rw.konst(v).is_some())?,
        ));
    } else if qk.inputs.len() != 2 {
        return None;
    }
    // The scores as scale * (q k^T) + bias, the steps replayed forwards.
    let s0 = rw.shape(qk.outputs[0]).to_vec();
    if s0 != ss {
        return None;
    }
    let (mut scale, mut bias, mut shape) = (1f32, None::<Vec<f32>>, s0.clone());
    for step in steps.iter().rev() {
        match step {
            ScoreStep::Scale(s) => {
                scale *= s;
                bias.iter_mut().flatten().for_each(|b| *b *= s);
            }
            ScoreStep::Reshape(to) => shape = to.clone(),
            ScoreStep::Add(c) => {
                let add = broadcast_to(rw.konst(*c)?, &shape)?;
                let b = bias.get_or_insert_with(|| vec![0.0; add.len()]);
                b.iter_mut().zip(add).for_each(|(b, a)| *b += a);
            }
        }
    }
    let lead = s0[..r - 2].to_vec();
    let (t, tk) = (s0[r - 2], s0[r - 1]);
    let out_shape = rw.shape(av.outputs[0]).to_vec();
    if out_shape.len() != r || out_shape[..r - 1] != s0[..r - 1] {
        return None;
    }
    let d = out_shape[r - 1];
    let (qb, q) = operand(rw, qk.input(0)?, &lead, 2)?;
    let (kb, k) = operand(rw, qk.input(1)?, &lead, 1)?;
    let (vb, v) = operand(rw, av.input(1)?, &lead, 2)?;
    let (qs, vs) = (rw.shape(qk.input(0)?), rw.shape(av.input(1)?));
    let shapes_fit = qs.last() == Some(&d) && vs.len() >= 2 && vs[vs.len() - 2] == tk;
    if !shapes_fit {
        return None;
    }
    let rows: usize = lead.iter().product();
    let bias = bias.map(|b| {
        let p = period(&b, rows);
        (p, HostTensor::f32(vec![p, t, tk], b[..p * t * tk].to_vec()))
    });
    let out = {
        let c = contiguous(&out_shape);
        Operand {
            off: 0,
            lead: c[..r - 2].iter().map(|d| d.1 as usize).collect(),
            tok: d,
        }
    };
    let strided = Strided {
        lead,
        t,
        tk,
        d,
        q,
        k,
        v,
        out,
        out_shape,
        bias_period: bias.as_ref().map(|b| b.0),
    };
    // more than two lead dims the kernel cannot merge: left unfused
    strided.kernel_lead()?;
    let op = TokenAttention {
        heads: 1,
        scale,
        strided: Some(Box::new(strided)),
    };
    Some((op, vec![Some(qb), Some(kb), Some(vb)], bias.map(|b| b.1)))
}
