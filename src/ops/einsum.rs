//! ONNX `Einsum` of one or two float operands: the equation (explicit `->` or implicit output,
//! `...` broadcast dimensions, repeated letters for diagonals, size-1 dimensions broadcasting)
//! is parsed at import and expanded against the input ranks. A batched matrix product
//! (`b..ij,b..jk->b..ik`, every letter once) runs as the MatMul kernel through reshaped views;
//! every other form runs as one dedicated kernel: per output element, the sum over the
//! contracted letters of the product of the operands, each read by per-letter strides.

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::matmul::MatMul;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::{dispatch_grid, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, DType, HostTensor, Tensor};

const WG: u32 = 256;
/// Output letters and contracted letters, each at most this many.
use crate::ops::layout::MAX_RANK;
/// The ellipsis in a parsed term (expanded to labels `0..E` once ranks are known).
const ELLIPSIS: u8 = b'.';

#[derive(Clone, Debug, PartialEq)]
pub struct Einsum {
    pub equation: String,
    /// Each operand's labels (letters; `ELLIPSIS` until `infer` expands it).
    pub terms: Vec<Vec<u8>>,
    /// The output's labels; None for the implicit form.
    pub output: Option<Vec<u8>>,
}

/// Labels of one term: letters and at most one `...`.
fn parse_term(t: &str) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let b = t.as_bytes();
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            c if c.is_ascii_alphabetic() => out.push(c),
            b'.' if b[i..].starts_with(b"...") => {
                if out.contains(&ELLIPSIS) {
                    return Err(format!("term `{t}` has two ellipses"));
                }
                out.push(ELLIPSIS);
                i += 2;
            }
            c => {
                return Err(format!(
                    "term `{t}`: `{}` is not a letter or `...`",
                    c as char
                ))
            }
        }
        i += 1;
    }
    Ok(out)
}

impl Einsum {
    pub fn from_onnx(n: &OnnxNode) -> Built<Einsum> {
        let equation = n
            .attrs
            .string("equation")
            .ok_or("attribute equation is required")?;
        Einsum::parse(&equation)
    }

    pub fn parse(equation: &str) -> Built<Einsum> {
        let eq: String = equation.chars().filter(|c| !c.is_whitespace()).collect();
        let (lhs, rhs) = match eq.split_once("->") {
            Some((l, r)) => (l, Some(r)),
            None => (eq.as_str(), None),
        };
        let terms = lhs
            .split(',')
            .map(parse_term)
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| format!("equation `{equation}`: {e}"))?;
        if terms.is_empty() || terms.len() > 2 {
            return Err(format!(
                "equation `{equation}` has {} operands; this runtime takes 1 or 2",
                terms.len()
            ));
        }
        let output = rhs
            .map(parse_term)
            .transpose()
            .map_err(|e| format!("equation `{equation}`: {e}"))?;
        if let Some(o) = &output {
            for (k, &c) in o.iter().enumerate() {
                if o[..k].contains(&c) {
                    return Err(format!(
                        "equation `{equation}`: output label `{}` is repeated",
                        c as char
                    ));
                }
                if c != ELLIPSIS && !terms.iter().any(|t| t.contains(&c)) {
                    return Err(format!(
                        "equation `{equation}`: output label `{}` is in no operand",
                        c as char
                    ));
                }
            }
        }
        Ok(Einsum {
            equation: equation.to_string(),
            terms,
            output,
        })
    }

    /// The terms and output with the ellipsis expanded for these input ranks (labels 0..E,
    /// right-aligned across operands as numpy broadcasting aligns them).
    fn expand(&self, ranks: &[usize]) -> std::result::Result<(Vec<Vec<u8>>, Vec<u8>), String> {
        if ranks.len() != self.terms.len() {
            return Err(format!(
                "equation `{}` names {} operands, the node has {}",
                self.equation,
                self.terms.len(),
                ranks.len()
            ));
        }
        let mut ell = Vec::new();
        for (t, &r) in self.terms.iter().zip(ranks) {
            let letters = t.iter().filter(|&&c| c != ELLIPSIS).count();
            let has = t.contains(&ELLIPSIS);
            if r < letters || (!has && r != letters) {
                return Err(format!(
                    "equation term `{}` does not fit a rank-{r} operand",
                    String::from_utf8_lossy(t)
                ));
            }
            ell.push(r - letters);
        }
        let e = ell.iter().copied().max().unwrap_or(0);
        let terms: Vec<Vec<u8>> = self
            .terms
            .iter()
            .zip(&ell)
            .map(|(t, &k)| {
                t.iter()
                    .flat_map(|&c| {
                        if c == ELLIPSIS {
                            ((e - k) as u8..e as u8).collect::<Vec<u8>>()
                        } else {
                            vec![c]
                        }
                    })
                    .collect()
            })
            .collect();
        let output = match &self.output {
            Some(o) => o
                .iter()
                .flat_map(|&c| {
                    if c == ELLIPSIS {
                        (0..e as u8).collect::<Vec<u8>>()
                    } else {
                        vec![c]
                    }
                })
                .collect(),
            None => {
                // Implicit: the broadcast dimensions, then the letters seen once, sorted.
                let mut count: BTreeMap<u8, usize> = BTreeMap::new();
                for t in &terms {
                    for &c in t.iter().filter(|c| c.is_ascii_alphabetic()) {
                        *count.entry(c).or_default() += 1;
                    }
                }
                (0..e as u8)
                    .chain(count.into_iter().filter(|x| x.1 == 1).map(|x| x.0))
                    .collect()
            }
        };
        if self.output.is_some() && e > 0 && !self.output.as_ref().unwrap().contains(&ELLIPSIS) {
            return Err(format!(
                "equation `{}`: the operands' `...` dimensions are missing from the output",
                self.equation
            ));
        }
        Ok((terms, output))
    }

    /// The size of every label (a size-1 dimension broadcasts; a repeated letter within one
    /// operand must match itself).
    fn sizes(
        &self,
        terms: &[Vec<u8>],
        shapes: &[&[usize]],
    ) -> std::result::Result<BTreeMap<u8, usize>, String> {
        let mut size: BTreeMap<u8, usize> = BTreeMap::new();
        for (t, s) in terms.iter().zip(shapes) {
            for (&c, &d) in t.iter().zip(s.iter()) {
                let e = size.entry(c).or_insert(d);
                if *e == 1 {
                    *e = d;
                } else if d != 1 && d != *e {
                    return Err(format!(
                        "equation `{}`: label `{}` has sizes {} and {d}",
                        self.equation,
                        label(c),
                        *e
                    ));
                }
            }
            for (k, &c) in t.iter().enumerate() {
                if let Some(j) = t[..k].iter().position(|&x| x == c) {
                    if s[j] != s[k] {
                        return Err(format!(
                            "equation `{}`: the diagonal `{}` has sizes {} and {}",
                            self.equation,
                            label(c),
                            s[j],
                            s[k]
                        ));
                    }
                }
            }
        }
        Ok(size)
    }

    /// Everything a run needs for these input shapes.
    fn layout(&self, shapes: &[&[usize]]) -> Result<Layout> {
        let err = |m: String| Error::invalid("Einsum", m);
        let ranks: Vec<usize> = shapes.iter().map(|s| s.len()).collect();
        let (terms, output) = self.expand(&ranks).map_err(err)?;
        let size = self.sizes(&terms, shapes).map_err(err)?;
        let summed: Vec<u8> = size
            .keys()
            .copied()
            .filter(|c| !output.contains(c))
            .collect();
        if output.len() > MAX_RANK || summed.len() > MAX_RANK {
            return Err(err(format!(
                "equation `{}`: at most {MAX_RANK} output and {MAX_RANK} summed labels",
                self.equation
            )));
        }
        // Element strides of each operand per label (summed over a repeated letter; 0 where
        // the operand lacks the label or broadcasts it).
        let strides: Vec<BTreeMap<u8, usize>> = terms
            .iter()
            .zip(shapes)
            .map(|(t, s)| {
                let mut m = BTreeMap::new();
                let mut st = 1;
                for k in (0..t.len()).rev() {
                    if s[k] != 1 {
                        *m.entry(t[k]).or_insert(0) += st;
                    }
                    st *= s[k];
                }
                m
            })
            .collect();
        let per = |labels: &[u8]| -> Vec<Vec<usize>> {
            strides
                .iter()
                .map(|m| {
                    labels
                        .iter()
                        .map(|c| m.get(c).copied().unwrap_or(0))
                        .collect()
                })
                .collect()
        };
        Ok(Layout {
            out_shape: output.iter().map(|c| size[c]).collect(),
            sum_shape: summed.iter().map(|c| size[c]).collect(),
            out_strides: per(&output),
            sum_strides: per(&summed),
            matmul: matmul_form(&terms, &output, shapes),
        })
    }
}

fn label(c: u8) -> String {
    if c.is_ascii_alphabetic() {
        (c as char).to_string()
    } else {
        format!("...[{c}]")
    }
}

struct Layout {
    out_shape: Vec<usize>,
    sum_shape: Vec<usize>,
    /// Per operand, its stride for each output / summed label.
    out_strides: Vec<Vec<usize>>,
    sum_strides: Vec<Vec<usize>>,
    /// `[B, I, J]`, `[B, J, K]` views when the contraction is a batched matrix product.
    matmul: Option<([usize; 3], [usize; 3])>,
}

/// `a = batch ++ i ++ j`, `b = batch ++ j ++ k`, `out = batch ++ i ++ k` (every label once per
/// term, no broadcasting): the `[B, I, J]` and `[B, J, K]` shapes the MatMul kernel takes.
fn matmul_form(
    terms: &[Vec<u8>],
    out: &[u8],
    shapes: &[&[usize]],
) -> Option<([usize; 3], [usize; 3])> {
    let [a, b] = terms else { return None };
    let once = |t: &[u8]| (0..t.len()).all(|k| !t[..k].contains(&t[k]));
    if !once(a) || !once(b) {
        return None;
    }
    let nb = a
        .iter()
        .zip(b.iter())
        .zip(out.iter())
        .take_while(|((x, y), z)| x == y && y == z)
        .count();
    let i: Vec<u8> = a[nb..]
        .iter()
        .copied()
        .take_while(|c| out.contains(c) && !b.contains(c))
        .collect();
    let j = &a[nb + i.len()..];
    let k = &b[nb + j.len().min(b.len() - nb)..];
    let form = b.len() >= nb + j.len()
        && b[nb..nb + j.len()] == *j
        && j.iter().all(|c| !out.contains(c))
        && k.iter().all(|c| !a.contains(c))
        && out[nb..] == [i.as_slice(), k].concat();
    if !form {
        return None;
    }
    let (sa, sb) = (shapes[0], shapes[1]);
    if sa[..nb] != sb[..nb] || sa[nb + i.len()..] != sb[nb..nb + j.len()] {
        return None; // broadcast sizes: the general kernel
    }
    let p = |s: &[usize]| s.iter().product::<usize>();
    let (bb, ii, jj) = (
        p(&sa[..nb]),
        p(&sa[nb..nb + i.len()]),
        p(&sa[nb + i.len()..]),
    );
    let kk = p(&sb[nb + j.len()..]);
    Some(([bb, ii, jj], [bb, jj, kk]))
}

crate::wgsl_struct! {
    pub(crate) struct EinsumParams {
        n: u32, n_sum: u32, rank: u32, sum_rank: u32,
        out_shape: [u32; MAX_RANK], sum_shape: [u32; MAX_RANK],
        a_out: [u32; MAX_RANK], a_sum: [u32; MAX_RANK],
        b_out: [u32; MAX_RANK], b_sum: [u32; MAX_RANK],
    }
}

fn fill(dst: &mut [u32; MAX_RANK], src: &[usize], pad: u32) {
    *dst = [pad; MAX_RANK];
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = s as u32;
    }
}

impl Op for Einsum {
    crate::op_name!("Einsum");
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        Ok(vec![self.layout(inputs)?.out_shape])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape.as_slice()).collect();
        let l = self.layout(&shapes)?;
        let two = inputs.len() == 2;
        let mut p = EinsumParams {
            n: numel(&l.out_shape) as u32,
            n_sum: numel(&l.sum_shape) as u32,
            rank: l.out_shape.len() as u32,
            sum_rank: l.sum_shape.len() as u32,
            out_shape: [1; MAX_RANK],
            sum_shape: [1; MAX_RANK],
            a_out: [0; MAX_RANK],
            a_sum: [0; MAX_RANK],
            b_out: [0; MAX_RANK],
            b_sum: [0; MAX_RANK],
        };
        fill(&mut p.out_shape, &l.out_shape, 1);
        fill(&mut p.sum_shape, &l.sum_shape, 1);
        fill(&mut p.a_out, &l.out_strides[0], 0);
        fill(&mut p.a_sum, &l.sum_strides[0], 0);
        if two {
            fill(&mut p.b_out, &l.out_strides[1], 0);
            fill(&mut p.b_sum, &l.sum_strides[1], 0);
        }
        let pipe = ctx.pipeline(
            &shader!("einsum"),
            "main",
            &[("TWO", if two { 1.0 } else { 0.0 })],
        )?;
        // One operand: it is bound as b too (never read).
        let b = if two { inputs[1] } else { inputs[0] };
        dispatch_grid(
            ctx,
            format!("Einsum {}", self.equation),
            &pipe,
            &[inputs[0], b, outputs[0]],
            &p,
            p.n.max(1).div_ceil(WG),
        )
        .map(Prepared::one)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape.as_slice()).collect();
        let l = self.layout(&shapes)?;
        let offset = |coords: &[usize], strides: &[usize]| -> usize {
            coords.iter().zip(strides).map(|(c, s)| c * s).sum()
        };
        let decode = |mut i: usize, shape: &[usize]| -> Vec<usize> {
            let mut c = vec![0; shape.len()];
            for d in (0..shape.len()).rev() {
                c[d] = i % shape[d];
                i /= shape[d];
            }
            c
        };
        let (n, ns) = (numel(&l.out_shape), numel(&l.sum_shape));
        let data = (0..n)
            .map(|i| {
                let oc = decode(i, &l.out_shape);
                let base: Vec<usize> = l.out_strides.iter().map(|s| offset(&oc, s)).collect();
                let mut acc = 0f64;
                for j in 0..ns {
                    let sc = decode(j, &l.sum_shape);
                    let mut v = 1f64;
                    for (k, t) in inputs.iter().enumerate() {
                        v *= t.data[base[k] + offset(&sc, &l.sum_strides[k])] as f64;
                    }
                    acc += v;
                }
                acc as f32
            })
            .collect();
        Ok(vec![Tensor {
            shape: l.out_shape,
            data,
        }])
    }
}

impl GraphOp for Einsum {
    crate::node_kind!("Einsum");
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let mut shapes = Vec::new();
        for i in 0..cx.inputs.len() {
            let x = cx.input(i)?;
            if x.dtype != DType::F32 {
                return Err(cx.err(format!(
                    "input {i} (`{}`) is {}; Einsum takes float tensors",
                    x.name,
                    x.dtype.name()
                )));
            }
            shapes.push(x.shape);
        }
        let l = self.layout(&shapes).map_err(|e| cx.err(e.to_string()))?;
        Ok(vec![(l.out_shape, DType::F32)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let Some(ins) = (0..cx.inputs.len())
            .map(|i| cx.konst(i).map(HostTensor::to_tensor))
            .collect::<Option<Vec<_>>>()
        else {
            return Ok(None);
        };
        let refs: Vec<&Tensor> = ins.iter().collect();
        let mut out = self.cpu(&refs).map_err(|e| cx.err(e.to_string()))?;
        Ok(Some(vec![out.remove(0).into()]))
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        let shapes: Vec<&[usize]> = (0..cx.inputs.len())
            .map(|i| cx.shape(i))
            .collect::<Result<_>>()?;
        let l = self.layout(&shapes).map_err(|e| cx.err(e.to_string()))?;
        if let Some((a, b)) = l.matmul {
            return Ok(vec![Kernel {
                op: Box::new(MatMul::default()),
                inputs: vec![(0, Some(a.to_vec())), (1, Some(b.to_vec()))],
                output: (0, Some(vec![a[0], a[1], b[2]])),
            }]);
        }
        Ok(vec![Kernel::over_present(self.clone(), cx)])
    }
}
