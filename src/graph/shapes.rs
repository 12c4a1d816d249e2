//! Static shape inference from the declared input shapes alone (no value_info needed).
//! Ops whose parameters arrive as inputs (Reshape's shape, Slice's starts, Resize's scales, ...)
//! read them from constants, so shape inference runs interleaved with constant folding
//! (`passes::fold`), which turns the Shape -> Gather -> Concat chains of torch export into
//! constants before a Reshape needs them. Resolved parameters are written into the op.

use crate::error::Result;
use crate::graph::ir::*;

fn ceil_div(a: i64, b: i64) -> i64 {
    (a + b - 1).div_euclid(b)
}

/// Numpy broadcasting of two shapes.
pub fn broadcast(node: &Node, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let r = a.len().max(b.len());
    let mut out = vec![0; r];
    for i in 0..r {
        let x = if i + a.len() >= r {
            a[i + a.len() - r]
        } else {
            1
        };
        let y = if i + b.len() >= r {
            b[i + b.len() - r]
        } else {
            1
        };
        out[i] = match (x, y) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return Err(node.err(format!("shapes {a:?} and {b:?} do not broadcast"))),
        };
    }
    Ok(out)
}

fn input_shape<'a>(g: &'a Graph, node: &Node, i: usize) -> Result<&'a [usize]> {
    match node.input(i) {
        Some(v) => Ok(&g.values[v].shape),
        None => Err(node.err(format!("input {i} is required"))),
    }
}

/// The constant values of input `i` as integers; None when the input is omitted.
fn const_ints(g: &Graph, node: &Node, i: usize, what: &str) -> Result<Option<Vec<i64>>> {
    match node.input(i) {
        None => Ok(None),
        Some(v) => match g.konst(v) {
            Some(t) => Ok(Some(t.as_i64())),
            None => Err(node.err(format!(
                "input {i} ({what}, `{}`) is computed at run time; this runtime needs it constant (static shapes)",
                g.values[v].name
            ))),
        },
    }
}

fn const_floats(g: &Graph, node: &Node, i: usize, what: &str) -> Result<Option<Vec<f32>>> {
    match node.input(i) {
        None => Ok(None),
        Some(v) => match g.konst(v) {
            Some(t) => Ok(Some(t.as_f32())),
            None => Err(node.err(format!(
                "input {i} ({what}, `{}`) must be a constant",
                g.values[v].name
            ))),
        },
    }
}

fn fill(v: &mut Vec<usize>, n: usize, d: usize) {
    if v.is_empty() {
        *v = vec![d; n];
    }
}

/// Fills window defaults and resolves auto_pad into explicit pads. `kernel` is the kernel's
/// spatial shape when the op has weights.
fn resolve_window(
    node: &Node,
    w: &mut Window,
    spatial: &[usize],
    kernel: Option<&[usize]>,
    transpose: bool,
) -> Result<()> {
    let n = spatial.len();
    if w.kernel_shape.is_empty() {
        match kernel {
            Some(k) => w.kernel_shape = k.to_vec(),
            None => return Err(node.err("kernel_shape is required")),
        }
    }
    fill(&mut w.strides, n, 1);
    fill(&mut w.dilations, n, 1);
    fill(&mut w.pads, 2 * n, 0);
    if w.kernel_shape.len() != n
        || w.strides.len() != n
        || w.dilations.len() != n
        || w.pads.len() != 2 * n
    {
        return Err(node.err(format!(
            "kernel_shape {:?} / strides {:?} / dilations {:?} / pads {:?} do not fit {} spatial dims",
            w.kernel_shape, w.strides, w.dilations, w.pads, n
        )));
    }
    if w.strides
        .iter()
        .chain(&w.dilations)
        .chain(&w.kernel_shape)
        .any(|&s| s == 0)
    {
        return Err(node.err("kernel_shape, strides and dilations must be positive"));
    }
    if !transpose && matches!(w.auto_pad, AutoPad::SameUpper | AutoPad::SameLower) {
        for i in 0..n {
            let out = ceil_div(spatial[i] as i64, w.strides[i] as i64);
            let ek = ((w.kernel_shape[i] - 1) * w.dilations[i] + 1) as i64;
            let total = ((out - 1) * w.strides[i] as i64 + ek - spatial[i] as i64).max(0) as usize;
            let small = total / 2;
            let (b, e) = if w.auto_pad == AutoPad::SameUpper {
                (small, total - small)
            } else {
                (total - small, small)
            };
            w.pads[i] = b;
            w.pads[i + n] = e;
        }
    } else if w.auto_pad == AutoPad::Valid {
        w.pads = vec![0; 2 * n];
    }
    Ok(())
}

fn pool_out(node: &Node, w: &Window, spatial: &[usize], ceil_mode: bool) -> Result<Vec<usize>> {
    let n = spatial.len();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let ek = ((w.kernel_shape[i] - 1) * w.dilations[i] + 1) as i64;
        let padded = spatial[i] as i64 + (w.pads[i] + w.pads[i + n]) as i64;
        let s = w.strides[i] as i64;
        if padded < ek {
            return Err(node.err(format!(
                "kernel extent {ek} is larger than the padded input ({padded}) on spatial dim {i}"
            )));
        }
        let o = if matches!(w.auto_pad, AutoPad::SameUpper | AutoPad::SameLower) {
            ceil_div(spatial[i] as i64, s)
        } else if ceil_mode {
            let mut o = ceil_div(padded - ek, s) + 1;
            // The last window must start inside the input or its begin padding.
            if (o - 1) * s >= spatial[i] as i64 + w.pads[i] as i64 {
                o -= 1;
            }
            o
        } else {
            (padded - ek) / s + 1
        };
        out.push(o.max(0) as usize);
    }
    Ok(out)
}

/// Normalizes a list of axes against `rank` (negative allowed), rejecting duplicates.
pub fn norm_axes(node: &Node, axes: &[i64], rank: usize) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for &a in axes {
        let x = norm_axis(node, a, rank)?;
        if out.contains(&x) {
            return Err(node.err(format!("axis {a} is repeated")));
        }
        out.push(x);
    }
    Ok(out)
}

/// Infers the output shapes and dtypes of node `idx` (inputs already known).
pub fn infer_node(g: &mut Graph, idx: usize) -> Result<()> {
    let node = g.nodes[idx].clone();
    let mut op = node.op.clone();
    let s0 = || input_shape(g, &node, 0).map(|s| s.to_vec());
    let d0 = node
        .input(0)
        .map(|v| g.values[v].dtype)
        .unwrap_or(DType::F32);
    let mut dtypes = vec![d0; node.outputs.len()];
    let shapes: Vec<Vec<usize>> = match &mut op {
        Op::Conv { w, group, epi } => {
            let x = s0()?;
            let k = input_shape(g, &node, 1)?.to_vec();
            if x.len() < 3 || k.len() != x.len() {
                return Err(node.err(format!(
                    "input {x:?} and weight {k:?} must both be (N, C, spatial...) of one rank"
                )));
            }
            if x[1] != k[1] * *group || k[0] % *group != 0 {
                return Err(node.err(format!(
                    "input channels {} and weight {k:?} do not fit group={group}",
                    x[1]
                )));
            }
            if let Some(b) = node.input(2) {
                if g.values[b].shape != [k[0]] {
                    return Err(node.err(format!(
                        "bias shape {:?}, expected [{}]",
                        g.values[b].shape, k[0]
                    )));
                }
            }
            resolve_window(&node, w, &x[2..], Some(&k[2..]), false)?;
            let mut out = vec![x[0], k[0]];
            let n = x.len() - 2;
            for i in 0..n {
                let ek = (w.kernel_shape[i] - 1) * w.dilations[i] + 1;
                let padded = x[2 + i] + w.pads[i] + w.pads[i + n];
                if padded < ek {
                    return Err(node.err(format!(
                        "kernel extent {ek} is larger than the padded input ({padded})"
                    )));
                }
                out.push((padded - ek) / w.strides[i] + 1);
            }
            if epi.residual.is_some() {
                if let Some(r) = node.input(3) {
                    if g.values[r].shape != out {
                        return Err(node.err("residual shape differs from the output"));
                    }
                }
            }
            vec![out]
        }
        Op::ConvTranspose {
            w,
            group,
            output_padding,
            output_shape,
        } => {
            let x = s0()?;
            let k = input_shape(g, &node, 1)?.to_vec();
            if x.len() < 3 || k.len() != x.len() || x[1] != k[0] || k[0] % *group != 0 {
                return Err(node.err(format!("input {x:?} and weight {k:?} do not fit (weight is (C, M/group, k...)), group={group}")));
            }
            let n = x.len() - 2;
            let auto = w.auto_pad;
            resolve_window(&node, w, &x[2..], Some(&k[2..]), true)?;
            fill(output_padding, n, 0);
            let mut out = vec![x[0], k[1] * *group];
            let want: Vec<usize> = if output_shape.len() == n + 2 {
                output_shape[2..].to_vec()
            } else {
                output_shape.clone()
            };
            for i in 0..n {
                let ek = ((w.kernel_shape[i] - 1) * w.dilations[i] + 1) as i64;
                let full =
                    w.strides[i] as i64 * (x[2 + i] as i64 - 1) + output_padding[i] as i64 + ek;
                let target = if !want.is_empty() {
                    Some(want[i] as i64)
                } else if matches!(auto, AutoPad::SameUpper | AutoPad::SameLower) {
                    Some((x[2 + i] * w.strides[i]) as i64)
                } else {
                    None
                };
                if let Some(t) = target {
                    // A target past the full output is reached with extra output padding
                    // (those cells get no kernel contribution, as onnxruntime computes).
                    if t > full {
                        output_padding[i] += (t - full) as usize;
                    }
                    let total = (full - t).max(0) as usize;
                    let (b, e) = if auto == AutoPad::SameUpper {
                        (total / 2, total - total / 2)
                    } else {
                        (total - total / 2, total / 2)
                    };
                    w.pads[i] = b;
                    w.pads[i + n] = e;
                }
                let o = full.max(target.unwrap_or(0)) - (w.pads[i] + w.pads[i + n]) as i64;
                if o <= 0 {
                    return Err(node.err("output would be empty"));
                }
                out.push(o as usize);
            }
            w.auto_pad = AutoPad::NotSet;
            output_shape.clear();
            vec![out]
        }
        Op::Unary(u) => {
            if let Unary::Clip(lo, hi) = u {
                if let Some(v) = const_floats(g, &node, 1, "min")? {
                    *lo = v.first().copied().unwrap_or(f32::NEG_INFINITY);
                }
                if let Some(v) = const_floats(g, &node, 2, "max")? {
                    *hi = v.first().copied().unwrap_or(f32::INFINITY);
                }
            }
            vec![s0()?]
        }
        Op::Binary(_) => vec![broadcast(&node, &s0()?, input_shape(g, &node, 1)?)?],
        Op::Equal => {
            dtypes = vec![DType::I64];
            vec![broadcast(&node, &s0()?, input_shape(g, &node, 1)?)?]
        }
        Op::Where => {
            dtypes = vec![node
                .input(1)
                .map(|v| g.values[v].dtype)
                .unwrap_or(DType::F32)];
            let s = broadcast(&node, &s0()?, input_shape(g, &node, 1)?)?;
            vec![broadcast(&node, &s, input_shape(g, &node, 2)?)?]
        }
        Op::Concat { axis } => {
            let first = s0()?;
            let a = norm_axis(&node, *axis, first.len())?;
            let mut out = first.clone();
            out[a] = 0;
            for i in 0..node.inputs.len() {
                let s = input_shape(g, &node, i)?;
                if s.len() != first.len() || (0..s.len()).any(|d| d != a && s[d] != first[d]) {
                    return Err(node.err(format!(
                        "input {i} has shape {s:?}, which does not match {first:?} off axis {a}"
                    )));
                }
                out[a] += s[a];
            }
            vec![out]
        }
        Op::Split {
            axis,
            split,
            num_outputs,
        } => {
            let x = s0()?;
            let a = norm_axis(&node, *axis, x.len())?;
            if let Some(v) = const_ints(g, &node, 1, "split")? {
                *split = v.into_iter().map(|x| x.max(0) as usize).collect();
            }
            if split.is_empty() {
                let n = (*num_outputs).max(1);
                let chunk = x[a].div_ceil(n);
                *split = (0..n)
                    .map(|i| chunk.min(x[a].saturating_sub(i * chunk)))
                    .collect();
            }
            if split.iter().sum::<usize>() != x[a] || split.len() != node.outputs.len() {
                return Err(node.err(format!(
                    "split {split:?} does not add up to dim {} of {x:?} over {} outputs",
                    x[a],
                    node.outputs.len()
                )));
            }
            split
                .iter()
                .map(|&n| {
                    let mut s = x.clone();
                    s[a] = n;
                    s
                })
                .collect()
        }
        Op::Slice {
            starts,
            ends,
            axes,
            steps,
        } => {
            let x = s0()?;
            let st = const_ints(g, &node, 1, "starts")?.unwrap_or_default();
            let en = const_ints(g, &node, 2, "ends")?.unwrap_or_default();
            let ax =
                const_ints(g, &node, 3, "axes")?.unwrap_or_else(|| (0..st.len() as i64).collect());
            let sp = const_ints(g, &node, 4, "steps")?.unwrap_or_else(|| vec![1; st.len()]);
            if en.len() != st.len() || ax.len() != st.len() || sp.len() != st.len() {
                return Err(node.err("starts, ends, axes and steps must have one length"));
            }
            let r = x.len();
            let mut fs: Vec<i64> = vec![0; r];
            let mut fe: Vec<i64> = x.iter().map(|&d| d as i64).collect();
            let mut fp: Vec<i64> = vec![1; r];
            let axn = norm_axes(&node, &ax, r)?;
            let mut out = x.clone();
            for (k, &a) in axn.iter().enumerate() {
                let d = x[a] as i64;
                let step = sp[k];
                if step == 0 {
                    return Err(node.err("a step of 0"));
                }
                let mut s = st[k];
                let mut e = en[k];
                if s < 0 {
                    s += d;
                }
                if e < 0 {
                    e += d;
                }
                let len;
                if step > 0 {
                    s = s.clamp(0, d);
                    e = e.clamp(0, d);
                    len = if e > s { ceil_div(e - s, step) } else { 0 };
                } else {
                    s = s.clamp(0, d - 1);
                    e = e.clamp(-1, d - 1);
                    len = if s > e { ceil_div(s - e, -step) } else { 0 };
                }
                fs[a] = s;
                fe[a] = e;
                fp[a] = step;
                out[a] = len as usize;
            }
            *starts = fs;
            *ends = fe;
            *axes = (0..r as i64).collect();
            *steps = fp;
            vec![out]
        }
        Op::Gather { axis } => {
            let x = s0()?;
            let a = norm_axis(&node, *axis, x.len())?;
            let idx = input_shape(g, &node, 1)?.to_vec();
            if let Some(t) = node.input(1).and_then(|v| g.konst(v)) {
                if let Some(&bad) = t
                    .as_i64()
                    .iter()
                    .find(|&&i| i < -(x[a] as i64) || i >= x[a] as i64)
                {
                    return Err(node.err(format!(
                        "index {bad} is out of range for dim {a} of size {}",
                        x[a]
                    )));
                }
            }
            let mut out = x[..a].to_vec();
            out.extend(&idx);
            out.extend(&x[a + 1..]);
            vec![out]
        }
        Op::Shape { start, end } => {
            let r = s0()?.len() as i64;
            let clampi = |v: i64| (if v < 0 { v + r } else { v }).clamp(0, r);
            let s = clampi(*start);
            let e = clampi(end.unwrap_or(r));
            dtypes = vec![DType::I64];
            vec![vec![(e - s).max(0) as usize]]
        }
        Op::Identity => vec![s0()?],
        Op::Reshape { allowzero } => {
            let x = s0()?;
            let want = const_ints(g, &node, 1, "shape")?
                .ok_or_else(|| node.err("shape input is required"))?;
            let mut out = Vec::new();
            let mut infer = None;
            for (i, &d) in want.iter().enumerate() {
                if d == -1 {
                    if infer.is_some() {
                        return Err(node.err("more than one -1 in the target shape"));
                    }
                    infer = Some(i);
                    out.push(1);
                } else if d == 0 && !*allowzero {
                    out.push(
                        *x.get(i).ok_or_else(|| {
                            node.err("0 in the target shape past the input's rank")
                        })?,
                    );
                } else if d < 0 {
                    return Err(node.err(format!("target dim {d}")));
                } else {
                    out.push(d as usize);
                }
            }
            let total: usize = x.iter().product();
            if let Some(i) = infer {
                let rest: usize = out.iter().product();
                if rest == 0 || total % rest != 0 {
                    return Err(node.err(format!("cannot reshape {x:?} into {want:?}")));
                }
                out[i] = total / rest;
            }
            if out.iter().product::<usize>() != total {
                return Err(node.err(format!(
                    "cannot reshape {x:?} ({total} elements) into {want:?}"
                )));
            }
            vec![out]
        }
        Op::Transpose { perm } => {
            let x = s0()?;
            if perm.is_empty() {
                *perm = (0..x.len()).rev().collect();
            }
            let mut seen = vec![false; x.len()];
            if perm.len() != x.len()
                || perm
                    .iter()
                    .any(|&p| p >= x.len() || std::mem::replace(&mut seen[p], true))
            {
                return Err(node.err(format!(
                    "perm {perm:?} is not a permutation of {} axes",
                    x.len()
                )));
            }
            vec![perm.iter().map(|&p| x[p]).collect()]
        }
        Op::Flatten { axis } => {
            let x = s0()?;
            let r = x.len() as i64;
            let a = if *axis < 0 { *axis + r } else { *axis };
            if a < 0 || a > r {
                return Err(node.err(format!("axis {axis} out of range for rank {r}")));
            }
            let a = a as usize;
            vec![vec![x[..a].iter().product(), x[a..].iter().product()]]
        }
        Op::Squeeze { axes } => {
            let x = s0()?;
            if let Some(v) = const_ints(g, &node, 1, "axes")? {
                *axes = Some(v);
            }
            let ax = match axes {
                Some(a) => norm_axes(&node, a, x.len())?,
                None => (0..x.len()).filter(|&i| x[i] == 1).collect(),
            };
            if let Some(&a) = ax.iter().find(|&&a| x[a] != 1) {
                return Err(node.err(format!("cannot squeeze axis {a} of size {}", x[a])));
            }
            *axes = Some(ax.iter().map(|&a| a as i64).collect());
            vec![(0..x.len())
                .filter(|i| !ax.contains(i))
                .map(|i| x[i])
                .collect()]
        }
        Op::Unsqueeze { axes } => {
            let x = s0()?;
            if let Some(v) = const_ints(g, &node, 1, "axes")? {
                *axes = Some(v);
            }
            let a = axes.clone().ok_or_else(|| node.err("axes are required"))?;
            let r = x.len() + a.len();
            let ax = norm_axes(&node, &a, r)?;
            let mut it = x.iter();
            vec![(0..r)
                .map(|i| {
                    if ax.contains(&i) {
                        1
                    } else {
                        *it.next().unwrap_or(&1)
                    }
                })
                .collect()]
        }
        Op::Expand => {
            let x = s0()?;
            let want = const_ints(g, &node, 1, "shape")?
                .ok_or_else(|| node.err("shape input is required"))?;
            let want: Vec<usize> = want.iter().map(|&d| d.max(0) as usize).collect();
            vec![broadcast(&node, &x, &want)?]
        }
        Op::MaxPool { w, ceil_mode, .. } | Op::AveragePool { w, ceil_mode, .. } => {
            let x = s0()?;
            if x.len() < 3 {
                return Err(node.err(format!("input {x:?} must be (N, C, spatial...)")));
            }
            resolve_window(&node, w, &x[2..], None, false)?;
            let mut out = x[..2].to_vec();
            out.extend(pool_out(&node, w, &x[2..], *ceil_mode)?);
            w.auto_pad = AutoPad::NotSet;
            vec![out]
        }
        Op::GlobalAveragePool => {
            let x = s0()?;
            if x.len() < 3 {
                return Err(node.err(format!("input {x:?} must be (N, C, spatial...)")));
            }
            let mut out = x[..2].to_vec();
            out.extend(std::iter::repeat_n(1, x.len() - 2));
            vec![out]
        }
        Op::BatchNorm { .. } => {
            let x = s0()?;
            if x.len() < 2 {
                return Err(node.err("input must be (N, C, ...)"));
            }
            for i in 1..5 {
                if input_shape(g, &node, i)? != [x[1]] {
                    return Err(node.err(format!("input {i} must have shape [{}]", x[1])));
                }
            }
            vec![x]
        }
        Op::MatMul => {
            let a = s0()?;
            let b = input_shape(g, &node, 1)?.to_vec();
            if a.is_empty() || b.is_empty() {
                return Err(node.err("MatMul of a scalar"));
            }
            let a2 = if a.len() == 1 {
                vec![1, a[0]]
            } else {
                a.clone()
            };
            let b2 = if b.len() == 1 {
                vec![b[0], 1]
            } else {
                b.clone()
            };
            let (m, k) = (a2[a2.len() - 2], a2[a2.len() - 1]);
            let (k2, n) = (b2[b2.len() - 2], b2[b2.len() - 1]);
            if k != k2 {
                return Err(node.err(format!("inner dims differ: {a:?} x {b:?}")));
            }
            let mut out = broadcast(&node, &a2[..a2.len() - 2], &b2[..b2.len() - 2])?;
            if a.len() > 1 {
                out.push(m);
            }
            if b.len() > 1 {
                out.push(n);
            }
            vec![out]
        }
        Op::Gemm {
            trans_a, trans_b, ..
        } => {
            let a = s0()?;
            let b = input_shape(g, &node, 1)?.to_vec();
            if a.len() != 2 || b.len() != 2 {
                return Err(node.err(format!("A {a:?} and B {b:?} must be 2-D")));
            }
            let (m, k) = if *trans_a { (a[1], a[0]) } else { (a[0], a[1]) };
            let (k2, n) = if *trans_b { (b[1], b[0]) } else { (b[0], b[1]) };
            if k != k2 {
                return Err(node.err(format!("inner dims differ: A {a:?}, B {b:?}")));
            }
            if let Some(c) = node.input(2) {
                broadcast(&node, &g.values[c].shape, &[m, n])
                    .ok()
                    .filter(|s| s == &[m, n])
                    .ok_or_else(|| {
                        node.err(format!(
                            "C {:?} does not broadcast to [{m}, {n}]",
                            g.values[c].shape
                        ))
                    })?;
            }
            vec![vec![m, n]]
        }
        Op::Softmax { axis, .. } => {
            let x = s0()?;
            norm_axis(&node, *axis, x.len())?;
            vec![x]
        }
        Op::LayerNorm { axis, .. } => {
            let x = s0()?;
            let a = norm_axis(&node, *axis, x.len())?;
            for i in 1..3 {
                if let Some(v) = node.input(i) {
                    let s = &g.values[v].shape;
                    if broadcast(&node, s, &x[a..]).ok().as_deref() != Some(&x[a..]) {
                        return Err(node.err(format!(
                            "input {i} shape {s:?} does not broadcast to {:?}",
                            &x[a..]
                        )));
                    }
                }
            }
            let stats: Vec<usize> = (0..x.len()).map(|i| if i < a { x[i] } else { 1 }).collect();
            let mut out = vec![x];
            out.extend(std::iter::repeat_n(
                stats,
                node.outputs.len().saturating_sub(1),
            ));
            out
        }
        Op::ReduceMean {
            axes,
            keepdims,
            noop_with_empty_axes,
        } => {
            let x = s0()?;
            if let Some(v) = const_ints(g, &node, 1, "axes")? {
                *axes = Some(v);
            }
            let ax = match axes.as_deref() {
                Some(a) if !a.is_empty() => norm_axes(&node, a, x.len())?,
                _ if *noop_with_empty_axes => vec![],
                _ => (0..x.len()).collect(),
            };
            *axes = Some(ax.iter().map(|&a| a as i64).collect());
            *noop_with_empty_axes = false;
            let out = if *keepdims {
                (0..x.len())
                    .map(|i| if ax.contains(&i) { 1 } else { x[i] })
                    .collect()
            } else {
                (0..x.len())
                    .filter(|i| !ax.contains(i))
                    .map(|i| x[i])
                    .collect()
            };
            vec![out]
        }
        Op::GridSample { .. } => {
            let x = s0()?;
            let gs = input_shape(g, &node, 1)?.to_vec();
            if x.len() != 4 || gs.len() != 4 || gs[0] != x[0] || gs[3] != 2 {
                return Err(node.err(format!(
                    "input {x:?} and grid {gs:?}: expected (N, C, H, W) and (N, Ho, Wo, 2)"
                )));
            }
            vec![vec![x[0], x[1], gs[1], gs[2]]]
        }
        Op::IpmWarp { out_h, out_w, .. } => {
            let x = s0()?;
            vec![vec![x[0], x[1], *out_h, *out_w]]
        }
        Op::TokenAttention { .. } => vec![s0()?],
        Op::Resize(r) => {
            let x = s0()?;
            let rank = x.len();
            let ax = match &r.axes {
                Some(a) => norm_axes(&node, a, rank)?,
                None => (0..rank).collect(),
            };
            let roi = const_floats(g, &node, 1, "roi")?.unwrap_or_default();
            let scales = const_floats(g, &node, 2, "scales")?.unwrap_or_default();
            let sizes = const_ints(g, &node, 3, "sizes")?.unwrap_or_default();
            let mut sc = vec![1f32; rank];
            let mut out = x.clone();
            if !scales.is_empty() {
                if scales.len() != ax.len() {
                    return Err(node.err(format!("{} scales for {} axes", scales.len(), ax.len())));
                }
                for (k, &a) in ax.iter().enumerate() {
                    if scales[k] <= 0.0 {
                        return Err(node.err(format!("scale {} must be positive", scales[k])));
                    }
                    sc[a] = scales[k];
                    out[a] = (x[a] as f32 * scales[k]).floor() as usize;
                }
            } else if !sizes.is_empty() {
                if sizes.len() != ax.len() {
                    return Err(node.err(format!("{} sizes for {} axes", sizes.len(), ax.len())));
                }
                let ratio: Vec<f32> = ax
                    .iter()
                    .enumerate()
                    .map(|(k, &a)| sizes[k] as f32 / x[a] as f32)
                    .collect();
                let keep = match r.keep_aspect_ratio_policy.as_str() {
                    "not_larger" => Some(ratio.iter().cloned().fold(f32::INFINITY, f32::min)),
                    "not_smaller" => Some(ratio.iter().cloned().fold(0.0, f32::max)),
                    _ => None,
                };
                for (k, &a) in ax.iter().enumerate() {
                    match keep {
                        Some(s) => {
                            sc[a] = s;
                            out[a] = (s * x[a] as f32).round() as usize;
                        }
                        None => {
                            sc[a] = ratio[k];
                            out[a] = sizes[k].max(0) as usize;
                        }
                    }
                }
            } else {
                return Err(node.err("either scales or sizes must be given"));
            }
            // roi: starts then ends for the listed axes; expand to all dims.
            let mut full_roi = vec![0f32; 2 * rank];
            for a in 0..rank {
                full_roi[rank + a] = 1.0;
            }
            if r.coord == CoordMode::TfCropAndResize {
                if roi.len() != 2 * ax.len() {
                    return Err(node.err(format!(
                        "roi has {} values; tf_crop_and_resize needs {}",
                        roi.len(),
                        2 * ax.len()
                    )));
                }
                for (k, &a) in ax.iter().enumerate() {
                    full_roi[a] = roi[k];
                    full_roi[rank + a] = roi[ax.len() + k];
                }
            }
            r.scales = sc;
            r.roi = full_roi;
            r.axes = None;
            vec![out]
        }
        Op::ArgMax { axis, keepdims, .. } => {
            let x = s0()?;
            let a = norm_axis(&node, *axis, x.len())?;
            *axis = a as i64;
            dtypes = vec![DType::I64];
            let mut out = x.clone();
            if *keepdims {
                out[a] = 1;
            } else {
                out.remove(a);
            }
            vec![out]
        }
        Op::Cast { to } => {
            dtypes = vec![*to];
            vec![s0()?]
        }
        Op::ConstantOfShape { value } => {
            let s = const_ints(g, &node, 0, "shape")?
                .ok_or_else(|| node.err("shape input is required"))?;
            dtypes = vec![value.dtype()];
            vec![s.iter().map(|&d| d.max(0) as usize).collect()]
        }
        Op::Range => {
            let get = |i| -> Result<f64> {
                let t = node
                    .input(i)
                    .and_then(|v| g.konst(v))
                    .ok_or_else(|| node.err("start, limit and delta must be constants"))?;
                Ok(match &t.data {
                    Data::F32(v) => v.first().map(|&x| x as f64),
                    Data::I64(v) => v.first().map(|&x| x as f64),
                }
                .unwrap_or(0.0))
            };
            let (s, l, d) = (get(0)?, get(1)?, get(2)?);
            if d == 0.0 {
                return Err(node.err("delta 0"));
            }
            vec![vec![((l - s) / d).ceil().max(0.0) as usize]]
        }
    };
    if shapes.len() != node.outputs.len() {
        return Err(node.err(format!(
            "{} outputs expected, the model wires {}",
            shapes.len(),
            node.outputs.len()
        )));
    }
    for (k, &o) in node.outputs.iter().enumerate() {
        let v = &mut g.values[o];
        v.shape = shapes[k].clone();
        v.known = true;
        v.dtype = dtypes[k];
    }
    g.nodes[idx].op = op;
    Ok(())
}
