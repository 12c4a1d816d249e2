//! The view ops: Identity, Reshape, Flatten, Squeeze, Unsqueeze. They only relabel the shape,
//! so on the GPU they are views of their input's buffer (no kernel), and folding copies data.

use crate::error::Result;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::HostTensor;

#[derive(Clone, Debug, PartialEq)]
pub enum View {
    Identity,
    Reshape {
        allowzero: bool,
    },
    Flatten {
        axis: i64,
    },
    /// `axes` from the attribute (opset < 13) or input 1; None: every size-1 axis.
    Squeeze {
        axes: Option<Vec<i64>>,
    },
    Unsqueeze {
        axes: Option<Vec<i64>>,
    },
}

impl View {
    pub fn from_onnx(n: &OnnxNode) -> Built<View> {
        Ok(match n.op_type {
            "Identity" => View::Identity,
            "Reshape" => View::Reshape {
                allowzero: n.flag("allowzero"),
            },
            "Flatten" => View::Flatten {
                axis: n.attrs.int("axis", 1),
            },
            "Squeeze" => View::Squeeze {
                axes: n.attrs.ints("axes"),
            },
            "Unsqueeze" => View::Unsqueeze {
                axes: n.attrs.ints("axes"),
            },
            other => return Err(format!("{other} is not a view op")),
        })
    }
}

fn reshape(cx: &NodeCx, x: &[usize], allowzero: bool) -> Result<Vec<usize>> {
    let want = cx
        .const_ints(1, "shape")?
        .ok_or_else(|| cx.err("shape input is required"))?;
    let mut out = Vec::new();
    let mut infer = None;
    for (i, &d) in want.iter().enumerate() {
        if d == -1 {
            if infer.is_some() {
                return Err(cx.err("more than one -1 in the target shape"));
            }
            infer = Some(i);
            out.push(1);
        } else if d == 0 && !allowzero {
            out.push(
                *x.get(i)
                    .ok_or_else(|| cx.err("0 in the target shape past the input's rank"))?,
            );
        } else if d < 0 {
            return Err(cx.err(format!("target dim {d}")));
        } else {
            out.push(d as usize);
        }
    }
    let total: usize = x.iter().product();
    // The target dims are the model's numbers: their product may overflow (a fuzz finding),
    // and past the element limit it cannot equal the input's count anyway.
    let cannot = || {
        cx.err(format!(
            "cannot reshape {x:?} ({total} elements) into {want:?}"
        ))
    };
    if let Some(i) = infer {
        let rest = crate::tensor::checked_numel(&out).ok_or_else(cannot)?;
        if rest == 0 || total % rest != 0 {
            return Err(cx.err(format!("cannot reshape {x:?} into {want:?}")));
        }
        out[i] = total / rest;
    }
    if crate::tensor::checked_numel(&out) != Some(total) {
        return Err(cx.err(format!(
            "cannot reshape {x:?} ({total} elements) into {want:?}"
        )));
    }
    Ok(out)
}

impl GraphOp for View {
    fn host_inputs(&self) -> &'static [usize] {
        match self {
            View::Reshape { .. } | View::Squeeze { .. } | View::Unsqueeze { .. } => &[1],
            _ => &[],
        }
    }
    fn kind(&self) -> &'static str {
        match self {
            View::Identity => "Identity",
            View::Reshape { .. } => "Reshape",
            View::Flatten { .. } => "Flatten",
            View::Squeeze { .. } => "Squeeze",
            View::Unsqueeze { .. } => "Unsqueeze",
        }
    }
    fn is_view(&self) -> bool {
        true
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let xin = cx.input(0)?;
        let x = xin.shape;
        let out = match self {
            View::Identity => x.to_vec(),
            View::Reshape { allowzero } => reshape(cx, x, *allowzero)?,
            View::Flatten { axis } => {
                let r = x.len() as i64;
                let a = if *axis < 0 { *axis + r } else { *axis };
                if a < 0 || a > r {
                    return Err(cx.err(format!("axis {axis} out of range for rank {r}")));
                }
                let a = a as usize;
                vec![x[..a].iter().product(), x[a..].iter().product()]
            }
            View::Squeeze { axes } => {
                if let Some(v) = cx.const_ints(1, "axes")? {
                    *axes = Some(v);
                }
                let ax = match axes {
                    Some(a) => cx.axes(a, x.len())?,
                    None => (0..x.len()).filter(|&i| x[i] == 1).collect(),
                };
                if let Some(&a) = ax.iter().find(|&&a| x[a] != 1) {
                    return Err(cx.err(format!("cannot squeeze axis {a} of size {}", x[a])));
                }
                *axes = Some(ax.iter().map(|&a| a as i64).collect());
                (0..x.len())
                    .filter(|i| !ax.contains(i))
                    .map(|i| x[i])
                    .collect()
            }
            View::Unsqueeze { axes } => {
                if let Some(v) = cx.const_ints(1, "axes")? {
                    *axes = Some(v);
                }
                let a = axes.clone().ok_or_else(|| cx.err("axes are required"))?;
                let r = x.len() + a.len();
                let ax = cx.axes(&a, r)?;
                let mut it = x.iter();
                (0..r)
                    .map(|i| {
                        if ax.contains(&i) {
                            1
                        } else {
                            *it.next().unwrap_or(&1)
                        }
                    })
                    .collect()
            }
        };
        Ok(vec![(out, xin.dtype)])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        cx.fold_one(|x| Ok(x.data.clone()))
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![])
    }
}
