//! CPU evaluation of nodes whose inputs are all constant (constant folding). Layout and shape
//! ops work on both dtypes (the int64 Shape -> Gather -> Concat -> Reshape chains of torch
//! export); float math reuses the ops' CPU twins. Ops not listed here are never folded: they
//! run on the GPU with their constant inputs uploaded once.

use crate::error::Result;
use crate::graph::ir::*;
use crate::ops::layout::{concat_cpu, gather_cpu, Strided};
use crate::ops::Op as _;

fn map_data(
    d: &Data,
    f32f: impl Fn(&[f32]) -> Vec<f32>,
    i64f: impl Fn(&[i64]) -> Vec<i64>,
) -> Data {
    match d {
        Data::F32(v) => Data::F32(f32f(v)),
        Data::I64(v) => Data::I64(i64f(v)),
    }
}

fn to_dtype(t: &HostTensor, to: DType) -> Data {
    match (to, &t.data) {
        (DType::F32, Data::F32(v)) => Data::F32(v.clone()),
        (DType::F32, Data::I64(v)) => Data::F32(v.iter().map(|&x| x as f32).collect()),
        (DType::I64, Data::I64(v)) => Data::I64(v.clone()),
        (DType::I64, Data::F32(v)) => Data::I64(v.iter().map(|&x| x as i64).collect()),
    }
}

/// Elementwise over broadcast inputs: `f(a_index, b_index)` per output element.
fn broadcast_index(out: &[usize], ins: &[&[usize]]) -> Vec<Vec<usize>> {
    let n: usize = out.iter().product();
    ins.iter()
        .map(|s| {
            let st = Strided::broadcast(s, out);
            st.offsets(n)
        })
        .collect()
}

/// Evaluates `node` on constant inputs; Ok(None) when the op is not folded on the CPU.
pub fn eval(g: &Graph, node: &Node) -> Result<Option<Vec<HostTensor>>> {
    let ins: Vec<Option<&HostTensor>> = node
        .inputs
        .iter()
        .map(|i| i.and_then(|v| g.konst(v)))
        .collect();
    let x = || ins.first().copied().flatten();
    let out_shape = |k: usize| g.values[node.outputs[k]].shape.clone();
    let out_dtype = |k: usize| g.values[node.outputs[k]].dtype;
    let one = |data: Data| {
        Ok(Some(vec![HostTensor {
            shape: out_shape(0),
            data,
        }]))
    };
    let Some(x0) = x() else {
        return match &node.op {
            Op::Range => range(g, node).map(Some),
            _ => Ok(None),
        };
    };
    match &node.op {
        Op::Identity
        | Op::Reshape { .. }
        | Op::Flatten { .. }
        | Op::Squeeze { .. }
        | Op::Unsqueeze { .. } => one(x0.data.clone()),
        Op::Shape { .. } => unreachable_shape(g, node),
        Op::Cast { to } => one(to_dtype(x0, *to)),
        Op::Transpose { perm } => {
            let st = Strided::transpose(&x0.shape, perm);
            one(map_data(&x0.data, |v| st.apply(v), |v| st.apply(v)))
        }
        Op::Slice { starts, steps, .. } => {
            let st = Strided::slice(&x0.shape, starts, steps, &out_shape(0));
            one(map_data(&x0.data, |v| st.apply(v), |v| st.apply(v)))
        }
        Op::Expand => {
            let st = Strided::broadcast(&x0.shape, &out_shape(0));
            one(map_data(&x0.data, |v| st.apply(v), |v| st.apply(v)))
        }
        Op::Gather { axis } => {
            let Some(idx) = ins.get(1).copied().flatten() else {
                return Ok(None);
            };
            let a = norm_axis(node, *axis, x0.shape.len())?;
            let d = x0.shape[a] as i64;
            let idx: Vec<i64> = idx
                .as_i64()
                .iter()
                .map(|&i| if i < 0 { i + d } else { i })
                .collect();
            one(map_data(
                &x0.data,
                |v| gather_cpu(v, &x0.shape, a, &idx),
                |v| gather_cpu(v, &x0.shape, a, &idx),
            ))
        }
        Op::Concat { axis } => {
            let all: Option<Vec<&HostTensor>> = ins.iter().copied().collect();
            let Some(all) = all else { return Ok(None) };
            let a = norm_axis(node, *axis, x0.shape.len())?;
            let dtype = out_dtype(0);
            let data = match dtype {
                DType::F32 => {
                    let parts: Vec<(Vec<f32>, Vec<usize>)> =
                        all.iter().map(|t| (t.as_f32(), t.shape.clone())).collect();
                    Data::F32(concat_cpu(
                        &parts
                            .iter()
                            .map(|(d, s)| (d.as_slice(), s.as_slice()))
                            .collect::<Vec<_>>(),
                        a,
                    ))
                }
                DType::I64 => {
                    let parts: Vec<(Vec<i64>, Vec<usize>)> =
                        all.iter().map(|t| (t.as_i64(), t.shape.clone())).collect();
                    Data::I64(concat_cpu(
                        &parts
                            .iter()
                            .map(|(d, s)| (d.as_slice(), s.as_slice()))
                            .collect::<Vec<_>>(),
                        a,
                    ))
                }
            };
            one(data)
        }
        Op::Split { axis, split, .. } => {
            let a = norm_axis(node, *axis, x0.shape.len())?;
            let mut outs = Vec::new();
            let mut start = 0i64;
            for (k, &n) in split.iter().enumerate() {
                let mut starts = vec![0i64; x0.shape.len()];
                starts[a] = start;
                let steps = vec![1i64; x0.shape.len()];
                let st = Strided::slice(&x0.shape, &starts, &steps, &out_shape(k));
                outs.push(HostTensor {
                    shape: out_shape(k),
                    data: map_data(&x0.data, |v| st.apply(v), |v| st.apply(v)),
                });
                start += n as i64;
            }
            Ok(Some(outs))
        }
        Op::Unary(u) => {
            let op = crate::ops::elementwise::Unary::from(*u);
            let data = x0.as_f32().iter().map(|&v| op.apply(v)).collect();
            one(Data::F32(data))
        }
        Op::Binary(b) if ins.len() >= 2 => {
            let Some(y) = ins[1] else { return Ok(None) };
            let o = out_shape(0);
            let idx = broadcast_index(&o, &[&x0.shape, &y.shape]);
            let data = match (&x0.data, &y.data) {
                (Data::I64(a), Data::I64(c)) => Data::I64(
                    idx[0]
                        .iter()
                        .zip(&idx[1])
                        .map(|(&i, &j)| int_binary(*b, a[i], c[j]))
                        .collect(),
                ),
                _ => {
                    let (a, c) = (x0.as_f32(), y.as_f32());
                    let op = crate::ops::elementwise::Binary::from(*b);
                    Data::F32(
                        idx[0]
                            .iter()
                            .zip(&idx[1])
                            .map(|(&i, &j)| op.apply(a[i], c[j]))
                            .collect(),
                    )
                }
            };
            one(data)
        }
        Op::Equal => {
            let Some(y) = ins.get(1).copied().flatten() else {
                return Ok(None);
            };
            let o = out_shape(0);
            let idx = broadcast_index(&o, &[&x0.shape, &y.shape]);
            let (a, c) = (x0.as_f32(), y.as_f32());
            let (ai, ci) = (x0.as_i64(), y.as_i64());
            let int = x0.dtype() == DType::I64 && y.dtype() == DType::I64;
            one(Data::I64(
                idx[0]
                    .iter()
                    .zip(&idx[1])
                    .map(|(&i, &j)| {
                        if int {
                            (ai[i] == ci[j]) as i64
                        } else {
                            (a[i] == c[j]) as i64
                        }
                    })
                    .collect(),
            ))
        }
        Op::Where => {
            let (Some(a), Some(b)) = (ins.get(1).copied().flatten(), ins.get(2).copied().flatten())
            else {
                return Ok(None);
            };
            let o = out_shape(0);
            let idx = broadcast_index(&o, &[&x0.shape, &a.shape, &b.shape]);
            let c = x0.as_i64();
            let n = idx[0].len();
            let data = match out_dtype(0) {
                DType::I64 => {
                    let (a, b) = (a.as_i64(), b.as_i64());
                    Data::I64(
                        (0..n)
                            .map(|k| {
                                if c[idx[0][k]] != 0 {
                                    a[idx[1][k]]
                                } else {
                                    b[idx[2][k]]
                                }
                            })
                            .collect(),
                    )
                }
                DType::F32 => {
                    let (a, b) = (a.as_f32(), b.as_f32());
                    Data::F32(
                        (0..n)
                            .map(|k| {
                                if c[idx[0][k]] != 0 {
                                    a[idx[1][k]]
                                } else {
                                    b[idx[2][k]]
                                }
                            })
                            .collect(),
                    )
                }
            };
            one(data)
        }
        Op::ConstantOfShape { value } => {
            let n: usize = out_shape(0).iter().product();
            let data = match &value.data {
                Data::F32(v) => Data::F32(vec![v.first().copied().unwrap_or(0.0); n]),
                Data::I64(v) => Data::I64(vec![v.first().copied().unwrap_or(0); n]),
            };
            one(data)
        }
        Op::Range => range(g, node).map(Some),
        Op::ReduceMean { .. } => {
            let op = crate::ops::reduce::ReduceMean::from_ir(node, &x0.shape)?;
            let t = x0.to_tensor();
            let mut r = op.cpu(&[&t])?;
            let t = r.remove(0);
            one(Data::F32(t.data))
        }
        _ => Ok(None),
    }
}

fn unreachable_shape(g: &Graph, node: &Node) -> Result<Option<Vec<HostTensor>>> {
    shape_of(g, node).map(Some)
}

/// Shape is static: it folds even when its input is computed at run time.
pub fn shape_of(g: &Graph, node: &Node) -> Result<Vec<HostTensor>> {
    let Op::Shape { start, end } = &node.op else {
        return Ok(vec![]);
    };
    let s = node
        .input(0)
        .map(|v| g.values[v].shape.clone())
        .unwrap_or_default();
    let r = s.len() as i64;
    let c = |v: i64| (if v < 0 { v + r } else { v }).clamp(0, r) as usize;
    let (a, b) = (c(*start), c(end.unwrap_or(r)));
    let dims: Vec<i64> = s[a..b.max(a)].iter().map(|&d| d as i64).collect();
    Ok(vec![HostTensor::i64(vec![dims.len()], dims)])
}

fn range(g: &Graph, node: &Node) -> Result<Vec<HostTensor>> {
    let n = g.values[node.outputs[0]].shape[0];
    let get = |i: usize| node.input(i).and_then(|v| g.konst(v)).cloned();
    let (Some(s), Some(d)) = (get(0), get(2)) else {
        return Err(node.err("start and delta must be constants"));
    };
    Ok(vec![match (&s.data, &d.data) {
        (Data::I64(s), Data::I64(d)) => {
            let (s0, d0) = (
                s.first().copied().unwrap_or(0),
                d.first().copied().unwrap_or(0),
            );
            HostTensor::i64(vec![n], (0..n as i64).map(|k| s0 + k * d0).collect())
        }
        _ => {
            let (s, d) = (
                s.as_f32().first().copied().unwrap_or(0.0),
                d.as_f32().first().copied().unwrap_or(0.0),
            );
            HostTensor::f32(vec![n], (0..n).map(|k| s + k as f32 * d).collect())
        }
    }])
}

fn int_binary(b: Binary, x: i64, y: i64) -> i64 {
    match b {
        Binary::Add => x.wrapping_add(y),
        Binary::Sub => x.wrapping_sub(y),
        Binary::Mul => x.wrapping_mul(y),
        // ONNX integer Div truncates toward zero; a zero divisor yields 0 rather than a panic.
        Binary::Div => x.checked_div(y).unwrap_or(0),
        Binary::Pow => {
            if y < 0 {
                0
            } else {
                x.wrapping_pow(y.min(u32::MAX as i64) as u32)
            }
        }
    }
}
