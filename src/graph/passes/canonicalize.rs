//! Canonicalisation: rules of the rewriter (`graph::rewrite`) that bring each idiom to one form,
//! whatever the exporter wrote, so that the fusion rules (`passes::fuse`) match one form only.
//! Run to a fixed point before the fusions. Each rule is small and semantics-preserving:
//! - Gather with a constant scalar index -> Slice (one element of the axis) + Squeeze (a view);
//! - Div by an f32 constant -> Mul by its reciprocal;
//! - Mul(Mul(x, a), b) with scalar constants -> Mul(x, a b);
//! - a scalar Mul sinks below a view op or Transpose (Reshape(x s) -> Reshape(x) s) and out of
//!   an activation x activation MatMul (MatMul(q s, k) -> MatMul(q, k) s): the scales of q and k
//!   end up as one scale on the scores;
//! - chains of view ops collapse into one Reshape, Transpose -> Transpose into one Transpose;
//!   a Transpose that only moves size-1 axes becomes a Reshape (a view, no copy);
//! - identity ops (Transpose by the identity, all-zero Pad, full Slice, Resize to the same
//!   size) become Identity views;
//! - a Conv with constant weights loses the kernel rows / columns whose taps read only padding
//!   for every output position (ASPP's dilated 3x3 convs on small maps become 1x1 convs);
//! - Gemm with transB and a constant B takes B transposed once here (the row-major B of the
//!   vec4 kernels; torch's Linear exports transB = 1).

use crate::graph::ir::*;
use crate::graph::rewrite::{self, Rewriter, Rule};
use crate::ops::conv::ConvNode;
use crate::ops::layout::{GatherNode, Slice, TransposeNode};
use crate::ops::matmul::Gemm;
use crate::ops::pad::{PadMode, PadNode};
use crate::ops::resize::CoordMode;
use crate::ops::view::View;
use crate::ops::window::AutoPad;

/// How often each rule fired.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct CanonStats {
    pub gather_to_slice: usize,
    pub div_to_mul: usize,
    pub scale_merged: usize,
    pub scale_moved: usize,
    pub views_collapsed: usize,
    pub transposes_collapsed: usize,
    pub identities: usize,
    /// Convs whose kernel lost rows / columns of taps that only read padding.
    pub dead_taps: usize,
    /// Gemms whose constant B was transposed (transB dropped).
    pub gemm_b_transposed: usize,
    /// Sibling projections (MatMul + bias of one input) packed into one (q / k / v).
    pub projections_packed: usize,
}

const RULES: [Rule; 11] = [
    gather_to_slice,
    div_to_mul,
    mul_mul,
    scale_through_view,
    scale_through_matmul,
    view_chain,
    transpose_chain,
    identity,
    conv_dead_taps,
    gemm_constant_b,
    pack_projections,
];

pub fn run(g: &mut Graph) -> CanonStats {
    let n = rewrite::run(g, &RULES);
    CanonStats {
        gather_to_slice: n[0],
        div_to_mul: n[1],
        scale_merged: n[2],
        scale_moved: n[3] + n[4],
        views_collapsed: n[5],
        transposes_collapsed: n[6],
        identities: n[7],
        dead_taps: n[8],
        gemm_b_transposed: n[9],
        projections_packed: n[10],
    }
}

fn is_f32(rw: &Rewriter, v: ValueId) -> bool {
    rw.graph().values[v].dtype == DType::F32
}

fn i64_const(rw: &mut Rewriter, name: String, v: Vec<i64>) -> ValueId {
    rw.add_const(name, HostTensor::i64(vec![v.len()], v))
}

/// A node of `op` reading `inputs`, writing `outputs`.
fn node(name: String, op: Op, inputs: Vec<Option<ValueId>>, outputs: Vec<ValueId>) -> Node {
    Node {
        name,
        op,
        inputs,
        outputs,
    }
}

/// Gather(x, constant scalar i, axis) -> Squeeze(Slice(x, i..i + 1 on axis), axis).
fn gather_to_slice(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::Gather(GatherNode { axis }) = n.op else {
        return false;
    };
    let (Some(x), Some(iv)) = (n.input(0), n.input(1)) else {
        return false;
    };
    if !is_f32(rw, x) {
        return false; // new values are f32 (`Rewriter::add_value`)
    }
    let Some(idx) = rw.konst(iv).filter(|t| t.shape.is_empty()) else {
        return false;
    };
    let xs = rw.shape(x).to_vec();
    let r = xs.len() as i64;
    let a = if axis < 0 { axis + r } else { axis };
    if a < 0 || a >= r {
        return false;
    }
    let d = xs[a as usize] as i64;
    let i = idx.as_i64()[0];
    let i = if i < 0 { i + d } else { i };
    if i < 0 || i >= d {
        return false;
    }
    let (name, y) = (n.name.clone(), n.outputs[0]);
    let mut starts = vec![0; xs.len()];
    let mut ends: Vec<i64> = xs.iter().map(|&d| d as i64).collect();
    starts[a as usize] = i;
    ends[a as usize] = i + 1;
    let mut sliced = xs.clone();
    sliced[a as usize] = 1;
    let axes: Vec<i64> = (0..r).collect();
    let steps = vec![1; xs.len()];
    let c = [
        i64_const(rw, format!("{name}.starts"), starts.clone()),
        i64_const(rw, format!("{name}.ends"), ends.clone()),
        i64_const(rw, format!("{name}.axes"), axes.clone()),
        i64_const(rw, format!("{name}.steps"), steps.clone()),
    ];
    let sq_axes = i64_const(rw, format!("{name}.squeeze_axes"), vec![a]);
    let mid = rw.add_value(format!("{name}.slice"), sliced);
    let slice = Op::Slice(Slice {
        starts,
        ends,
        axes,
        steps,
    });
    let mut inputs = vec![Some(x)];
    inputs.extend(c.map(Some));
    let first = node(format!("{name}.slice"), slice, inputs, vec![mid]);
    let squeeze = Op::View(View::Squeeze {
        axes: Some(vec![a]),
    });
    let last = node(name, squeeze, vec![Some(mid), Some(sq_axes)], vec![y]);
    rw.replace_with(root, vec![first], last);
    true
}

/// Div(x, c) with an f32 constant c of nonzero finite values -> Mul(x, 1 / c).
fn div_to_mul(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    if n.op != Op::Binary(Binary::Div) || !is_f32(rw, n.outputs[0]) {
        return false;
    }
    let (x, Some(cv)) = (n.input(0), n.input(1)) else {
        return false;
    };
    let Some(c) = rw.konst(cv).filter(|t| t.dtype() == DType::F32) else {
        return false;
    };
    let d = c.as_f32();
    if d.iter().any(|&v| v == 0.0 || !v.is_finite()) {
        return false;
    }
    let t = HostTensor::f32(c.shape.clone(), d.iter().map(|v| 1.0 / v).collect());
    let name = format!("{}.reciprocal", n.name);
    let r = rw.add_const(name, t);
    rw.replace(root, Op::Binary(Binary::Mul), vec![x, Some(r)]);
    true
}

/// (x, s) when `n` is the f32 Mul(x, s) or Mul(s, x) of a scalar constant s that leaves x's
/// shape as it is.
fn scalar_mul(rw: &Rewriter, n: &Node) -> Option<(Option<ValueId>, f32)> {
    if n.op != Op::Binary(Binary::Mul) || !is_f32(rw, n.outputs[0]) {
        return None;
    }
    let out = rw.shape(n.outputs[0]);
    [(n.input(0), n.input(1)), (n.input(1), n.input(0))]
        .into_iter()
        .find_map(|(x, s)| {
            let s = rw.scalar(s)?;
            (rw.shape(x?) == out).then_some((x, s))
        })
}

/// `v` = a scalar Mul (`scalar_mul`) read only here: (x, s).
fn scaled(rw: &Rewriter, v: Option<ValueId>) -> Option<(Option<ValueId>, f32)> {
    let m = rw.sole_producer(v, |o| *o == Op::Binary(Binary::Mul))?;
    scalar_mul(rw, m)
}

/// Mul(Mul(x, a), b) with scalar constants -> Mul(x, a b).
fn mul_mul(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Some((y, b)) = scalar_mul(rw, n) else {
        return false;
    };
    let Some((x, a)) = scaled(rw, y) else {
        return false;
    };
    let name = format!("{}.scale", n.name);
    let s = rw.add_const(name, HostTensor::f32(vec![], vec![a * b]));
    rw.replace(root, Op::Binary(Binary::Mul), vec![x, Some(s)]);
    true
}

/// A view op or Transpose of Mul(x, s) (scalar s, read only there) -> Mul(view(x), s).
fn scale_through_view(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    if !matches!(n.op, Op::View(_) | Op::Transpose(_)) {
        return false;
    }
    let Some((x, s)) = scaled(rw, n.input(0)) else {
        return false;
    };
    let mut inputs = n.inputs.clone();
    inputs[0] = x;
    scale_after(rw, root, inputs, s);
    true
}

/// Replaces `root` by its own op on `inputs` (the scale stripped) followed by Mul(., s).
fn scale_after(rw: &mut Rewriter, root: usize, inputs: Vec<Option<ValueId>>, s: f32) {
    let n = rw.node(root);
    let (name, y, op) = (n.name.clone(), n.outputs[0], n.op.clone());
    let shape = rw.shape(y).to_vec();
    let mid = rw.add_value(format!("{name}.unscaled"), shape);
    let sv = rw.add_const(format!("{name}.scale"), HostTensor::f32(vec![], vec![s]));
    let first = node(format!("{name}.unscaled"), op, inputs, vec![mid]);
    let mul = node(
        name,
        Op::Binary(Binary::Mul),
        vec![Some(mid), Some(sv)],
        vec![y],
    );
    rw.replace_with(root, vec![first], mul);
}

/// MatMul(x s, y) or MatMul(x, y s) of two computed operands (attention's q k^T, not a layer
/// with constant weights), s a scalar -> MatMul(x, y) s.
fn scale_through_matmul(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::MatMul(mm) = &n.op else { return false };
    if n.inputs.len() != 2 || mm.epilogue != Epilogue::none() {
        return false;
    }
    let (a, b) = (n.input(0), n.input(1));
    if a.is_none_or(|v| rw.konst(v).is_some()) || b.is_none_or(|v| rw.konst(v).is_some()) {
        return false;
    }
    let (inputs, s) = match (scaled(rw, a), scaled(rw, b)) {
        (Some((x, s)), _) => (vec![x, b], s),
        (None, Some((y, s))) => (vec![a, y], s),
        (None, None) => return false,
    };
    scale_after(rw, root, inputs, s);
    true
}

/// A view op of a view op -> one Reshape of the first one's input (the inner one dies with its
/// last reader).
fn view_chain(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    if !matches!(n.op, Op::View(_)) {
        return false;
    }
    let Some(inner) = rw.producer(n.input(0), |o| matches!(o, Op::View(_))) else {
        return false;
    };
    let x = inner.input(0);
    let (name, shape) = (n.name.clone(), rw.shape(n.outputs[0]).to_vec());
    let dims = shape.iter().map(|&d| d as i64).collect();
    let sv = i64_const(rw, format!("{name}.shape"), dims);
    let op = Op::View(View::Reshape { allowzero: true });
    rw.replace(root, op, vec![x, Some(sv)]);
    true
}

/// Transpose(Transpose(x, p1), p2) -> Transpose(x, p1 o p2); a Transpose that keeps the order
/// of the axes longer than 1 -> Reshape (a view).
fn transpose_chain(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::Transpose(TransposeNode { perm }) = &n.op else {
        return false;
    };
    let xs = rw.shape(n.input(0).unwrap_or(0)).to_vec();
    let moved: Vec<usize> = perm.iter().copied().filter(|&p| xs[p] != 1).collect();
    let is_identity = perm.iter().enumerate().all(|(i, &p)| i == p);
    if !is_identity && moved.windows(2).all(|w| w[0] < w[1]) {
        let (name, shape) = (n.name.clone(), rw.shape(n.outputs[0]).to_vec());
        let x = n.input(0);
        let dims = shape.iter().map(|&d| d as i64).collect();
        let sv = i64_const(rw, format!("{name}.shape"), dims);
        let op = Op::View(View::Reshape { allowzero: true });
        rw.replace(root, op, vec![x, Some(sv)]);
        return true;
    }
    let Some(inner) = rw.producer(n.input(0), |o| matches!(o, Op::Transpose(_))) else {
        return false;
    };
    let Op::Transpose(TransposeNode { perm: p1 }) = &inner.op else {
        return false;
    };
    let composed: Vec<usize> = perm.iter().map(|&i| p1[i]).collect();
    let x = inner.input(0);
    rw.replace(
        root,
        Op::Transpose(TransposeNode { perm: composed }),
        vec![x],
    );
    true
}

/// Transpose by the identity, an all-zero constant Pad, a Slice of everything, a Resize to its
/// own size -> Identity.
fn identity(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let xs = rw.shape(n.input(0).unwrap_or(0));
    let same = match &n.op {
        Op::Transpose(TransposeNode { perm }) => perm.iter().enumerate().all(|(i, &p)| i == p),
        Op::Pad(PadNode {
            mode: PadMode::Constant,
            pads,
            ..
        }) => pads.iter().all(|&p| p == 0),
        Op::Slice(Slice {
            starts,
            ends,
            steps,
            ..
        }) => {
            starts.iter().all(|&s| s == 0)
                && steps.iter().all(|&s| s == 1)
                && ends.iter().zip(xs).all(|(&e, &d)| e == d as i64)
        }
        // To its own size at scale 1, every mode reads each input element at its own place
        // (SegFormer's decoder "upsamples" its 1/4 map to 1/4); tf_crop_and_resize crops.
        Op::Resize(r) => {
            r.coord != CoordMode::TfCropAndResize && r.scales.iter().all(|&s| s == 1.0)
        }
        _ => false,
    };
    if !same || n.input(0).is_none() || rw.shape(n.outputs[0]) != xs {
        return false;
    }
    let x = n.input(0);
    rw.replace(root, Op::View(View::Identity), vec![x]);
    true
}

/// The taps `lo..=hi` of one spatial axis of a conv that some output position reads in bounds
/// (None when none does), widened where the trimmed window would need a negative pad.
/// Returns (first tap, taps, dilation, pad begin, pad end) of the trimmed axis.
fn live_taps(
    h: usize,
    oh: usize,
    k: usize,
    [s, d, p]: [usize; 3],
) -> Option<(usize, usize, usize, usize, usize)> {
    let (h, s, d, p) = (h as i64, s as i64, d as i64, p as i64);
    let live = |t: usize| (0..oh as i64).any(|o| (0..h).contains(&(o * s + t as i64 * d - p)));
    let first = (0..k).find(|&t| live(t))?;
    let last = (0..k).rev().find(|&t| live(t))?;
    // Taps before p / d read the begin pad: the trimmed window starts at or before it.
    let lo = first.min((p / d) as usize);
    let pad_begin = p - lo as i64 * d;
    // The last output's window must still end inside the input or the end pad (no crop).
    for hi in last..k {
        let taps = hi - lo + 1;
        let dil = if taps == 1 { 1 } else { d };
        let extent = (taps as i64 - 1) * dil + 1;
        let pad_end = (oh as i64 - 1) * s + extent - h - pad_begin;
        if pad_end >= 0 {
            return Some((lo, taps, dil as usize, pad_begin as usize, pad_end as usize));
        }
    }
    None
}

/// Conv(x, constant w) where some leading / trailing kernel rows or columns only ever read
/// padding (zeros) -> the same conv with those taps cut off, the pads and dilation adjusted so
/// that every remaining tap reads what it read before (a kernel left with one tap on an axis
/// has dilation 1 there). Exact: the dropped taps only ever multiplied zeros.
fn conv_dead_taps(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::Conv(c) = &n.op else { return false };
    let (Some(x), Some(wv)) = (n.input(0), n.input(1)) else {
        return false;
    };
    let Some(w) = rw.konst(wv).filter(|t| t.dtype() == DType::F32) else {
        return false;
    };
    let (xs, ys, ws) = (rw.shape(x), rw.shape(n.outputs[0]), &w.shape);
    let nd = ws.len().saturating_sub(2);
    let win = &c.w;
    if nd == 0
        || xs.len() != nd + 2
        || ys.len() != nd + 2
        || [&win.strides, &win.dilations].iter().any(|v| v.len() != nd)
        || win.pads.len() != 2 * nd
    {
        return false;
    }
    let mut axes = Vec::with_capacity(nd);
    for i in 0..nd {
        let sdp = [win.strides[i], win.dilations[i], win.pads[i]];
        let Some(a) = live_taps(xs[2 + i], ys[2 + i], ws[2 + i], sdp) else {
            return false; // no tap reads the input: left as it is (rare, not worth a rule)
        };
        axes.push(a);
    }
    if axes.iter().zip(&ws[2..]).all(|(a, &k)| a.1 == k) {
        return false;
    }
    // The kept block of the weights, [Cout, Cin/g, taps...], row-major.
    let old = w.as_f32();
    let mut shape = ws[..2].to_vec();
    shape.extend(axes.iter().map(|a| a.1));
    let numel: usize = shape.iter().product();
    let mut data = Vec::with_capacity(numel);
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..numel {
        let mut off = 0;
        for (j, &ix) in idx.iter().enumerate() {
            let src = if j < 2 { ix } else { ix + axes[j - 2].0 };
            off = off * ws[j] + src;
        }
        data.push(old[off]);
        for j in (0..idx.len()).rev() {
            idx[j] += 1;
            if idx[j] < shape[j] {
                break;
            }
            idx[j] = 0;
        }
    }
    let mut node = ConvNode::clone(c);
    node.w.kernel_shape = shape[2..].to_vec();
    for (i, &(_, _, dil, pb, pe)) in axes.iter().enumerate() {
        node.w.dilations[i] = dil;
        node.w.pads[i] = pb;
        node.w.pads[i + nd] = pe;
    }
    node.w.auto_pad = AutoPad::NotSet; // the pads are explicit now
    let name = format!("{}.live_taps", n.name);
    let mut inputs = n.inputs.clone();
    let wid = rw.add_const(name, HostTensor::f32(shape, data));
    inputs[1] = Some(wid);
    rw.replace(root, Op::Conv(node), inputs);
    true
}

/// Gemm(A, B, transB = 1) with a constant f32 B [N, K] -> Gemm(A, B^T, transB = 0), B^T [K, N]
/// computed here once.
fn gemm_constant_b(rw: &mut Rewriter, root: usize) -> bool {
    let n = rw.node(root);
    let Op::Gemm(gm) = &n.op else { return false };
    if !gm.trans_b {
        return false;
    }
    let Some(b) = n.input(1).and_then(|v| rw.konst(v)) else {
        return false;
    };
    if b.dtype() != DType::F32 || b.shape.len() != 2 {
        return false;
    }
    let (rows, cols) = (b.shape[0], b.shape[1]);
    let d = b.as_f32();
    let t: Vec<f32> = (0..rows * cols)
        .map(|i| d[(i % rows) * cols + i / rows])
        .collect();
    let op = Op::Gemm(Gemm {
        trans_b: false,
        ..gm.clone()
    });
    let (name, mut inputs) = (format!("{}.b_transposed", n.name), n.inputs.clone());
    let bt = rw.add_const(name, HostTensor::f32(vec![cols, rows], t));
    inputs[1] = Some(bt);
    rw.replace(root, op, inputs);
    true
}

/// (A, B, bias) of `n` when it is Add(MatMul(A, B), bias) or its mirror, B a constant f32
/// [K, N], bias a constant f32 [N], the product read by this Add alone.
fn projection(rw: &Rewriter, n: &Node) -> Option<(ValueId, ValueId, ValueId)> {
    if n.op != Op::Binary(Binary::Add) {
        return None;
    }
    [(n.input(0), n.input(1)), (n.input(1), n.input(0))]
        .into_iter()
        .find_map(|(p, b)| {
            let mm = rw.sole_producer(
                p,
                |o| matches!(o, Op::MatMul(m) if *m == Default::default()),
            )?;
            let (a, w, b) = (mm.input(0)?, mm.input(1)?, b?);
            let (wk, bk) = (rw.konst(w)?, rw.konst(b)?);
            let ok = mm.inputs.len() == 2
                && wk.dtype() == DType::F32
                && bk.dtype() == DType::F32
                && wk.shape.len() == 2
                && bk.shape == [wk.shape[1]]
                && is_f32(rw, a);
            ok.then_some((a, w, b))
        })
}

/// Projections of one input, Add(MatMul(A, B_i), b_i) for i = 1 .. n (attention's q, k and v
/// as three Linears) -> one Add(MatMul(A, [B_1 .. B_n]), [b_1 .. b_n]) and a Slice of its last
/// axis per projection: A is read once, and the attention rule reads q, k and v as views of
/// the packed product (as it does for one packed qkv Linear). Only where views and
/// Transposes alone read the projections (the head split). Fires at the first projection in
/// the node order; the packed product takes its place.
fn pack_projections(rw: &mut Rewriter, root: usize) -> bool {
    let Some((a, w0, _)) = projection(rw, rw.node(root)) else {
        return false;
    };
    let k = rw.shape(w0)[0];
    let out0 = rw.node(root).outputs[0];
    let lead = rw.shape(out0)[..rw.shape(out0).len() - 1].to_vec();
    // The live projections of A (each Add's own slot: `position` of its output).
    let sibs: Vec<(usize, ValueId, ValueId)> = (0..rw.graph().nodes.len())
        .filter(|&j| {
            let n = rw.node(j);
            n.outputs.len() == 1
                && n.outputs
                    .first()
                    .is_some_and(|&o| rw.position(o) == Some(j))
        })
        .filter_map(|j| {
            let (a2, w, b) = projection(rw, rw.node(j))?;
            let y = rw.node(j).outputs[0];
            let same = a2 == a
                && rw.shape(w)[0] == k
                && rw.shape(y)[..rw.shape(y).len() - 1] == lead[..]
                && is_f32(rw, y);
            same.then_some((j, w, b))
        })
        .collect();
    if sibs.len() < 2 || sibs[0].0 != root {
        return false;
    }
    // Only head splits read them (views and Transposes, which the attention rule traces
    // through): other readers (a gated MLP's Silu * up) would read copied slices.
    let head_split = |y: ValueId| {
        rw.graph().nodes.iter().enumerate().all(|(j, n)| {
            let live = n
                .outputs
                .first()
                .is_some_and(|&o| rw.position(o) == Some(j));
            !live || !n.inputs.contains(&Some(y)) || matches!(n.op, Op::View(_) | Op::Transpose(_))
        })
    };
    if !sibs.iter().all(|s| head_split(rw.node(s.0).outputs[0])) {
        return false;
    }
    let ns: Vec<usize> = sibs.iter().map(|s| rw.shape(s.1)[1]).collect();
    let total: usize = ns.iter().sum();
    let (mut wcat, mut bcat) = (vec![0f32; k * total], Vec::with_capacity(total));
    let mut off = 0;
    for (&(_, w, b), &n) in sibs.iter().zip(&ns) {
        let (wd, bd) = (
            rw.konst(w).map(|t| t.as_f32()),
            rw.konst(b).map(|t| t.as_f32()),
        );
        let (Some(wd), Some(bd)) = (wd, bd) else {
            return false;
        };
        for r in 0..k {
            wcat[r * total + off..r * total + off + n].copy_from_slice(&wd[r * n..(r + 1) * n]);
        }
        bcat.extend(bd);
        off += n;
    }
    let name = rw.node(root).name.clone();
    let wid = rw.add_const(
        format!("{name}.packed_w"),
        HostTensor::f32(vec![k, total], wcat),
    );
    let bid = rw.add_const(
        format!("{name}.packed_b"),
        HostTensor::f32(vec![total], bcat),
    );
    let mut shape = lead.clone();
    shape.push(total);
    let prod = rw.add_value(format!("{name}.packed_product"), shape.clone());
    let packed = rw.add_value(format!("{name}.packed"), shape.clone());
    let matmul = node(
        format!("{name}.packed_matmul"),
        Op::MatMul(Default::default()),
        vec![Some(a), Some(wid)],
        vec![prod],
    );
    let add = node(
        format!("{name}.packed_add"),
        Op::Binary(Binary::Add),
        vec![Some(prod), Some(bid)],
        vec![packed],
    );
    let r = shape.len();
    let mut off = 0;
    let mut slices = Vec::new();
    for (&(j, _, _), &n) in sibs.iter().zip(&ns) {
        let sname = format!("{}.packed_slice", rw.node(j).name);
        let mut starts = vec![0i64; r];
        let mut ends: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
        starts[r - 1] = off as i64;
        ends[r - 1] = (off + n) as i64;
        let axes: Vec<i64> = (0..r as i64).collect();
        let steps = vec![1i64; r];
        let c = [
            i64_const(rw, format!("{sname}.starts"), starts.clone()),
            i64_const(rw, format!("{sname}.ends"), ends.clone()),
            i64_const(rw, format!("{sname}.axes"), axes.clone()),
            i64_const(rw, format!("{sname}.steps"), steps.clone()),
        ];
        let mut inputs = vec![Some(packed)];
        inputs.extend(c.map(Some));
        let op = Op::Slice(Slice {
            starts,
            ends,
            axes,
            steps,
        });
        slices.push((j, node(sname, op, inputs, rw.node(j).outputs.clone())));
        off += n;
    }
    for (j, slice) in slices {
        if j == root {
            rw.replace_with(root, vec![matmul.clone(), add.clone()], slice);
        } else {
            rw.replace_with(j, Vec::new(), slice);
        }
    }
    true
}
