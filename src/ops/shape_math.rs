//! Shape arithmetic that torch export emits around shapes (Shape, Cast, CastLike,
//! ConstantOfShape, Range): evaluated on the CPU when every input is constant (Shape always:
//! shapes are static). Of these only the casts run on the GPU: between floats, from bools and
//! exact small integers (copies), and to bool (nonzero is true).

use crate::error::Result;
use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::tensor::{DType, Data, HostTensor};

#[derive(Clone, Debug, PartialEq)]
pub enum ShapeMath {
    Shape {
        start: i64,
        end: Option<i64>,
    },
    /// `to_bool`: the ONNX target is bool (nonzero becomes 1; int64 in this runtime's dtypes).
    Cast {
        to: DType,
        to_bool: bool,
    },
    /// Cast to input 1's dtype (a bool target casts as int64: the dtypes do not tell them apart).
    CastLike,
    ConstantOfShape {
        value: HostTensor,
    },
    Range,
}

impl ShapeMath {
    pub fn from_onnx(n: &OnnxNode) -> Built<ShapeMath> {
        Ok(match n.op_type {
            "Shape" => ShapeMath::Shape {
                start: n.attrs.int("start", 0),
                end: n.attrs.has("end").then(|| n.attrs.int("end", 0)),
            },
            "Cast" => {
                let to = n.attrs.int("to", 0);
                ShapeMath::Cast {
                    to: (n.dtype_of)(to).ok_or_else(|| format!("cast to dtype code {to}"))?,
                    to_bool: to == BOOL,
                }
            }
            "ConstantOfShape" => ShapeMath::ConstantOfShape {
                value: match n.attrs.tensor("value") {
                    None => HostTensor::f32(vec![1], vec![0.0]),
                    Some(t) => t?,
                },
            },
            "CastLike" => ShapeMath::CastLike,
            "Range" => ShapeMath::Range,
            other => return Err(format!("{other} is not a shape op")),
        })
    }
}

/// `start..end` of a rank-`r` shape, as Shape clamps them.
fn shape_range(start: i64, end: Option<i64>, r: usize) -> (usize, usize) {
    let r = r as i64;
    let c = |v: i64| (if v < 0 { v + r } else { v }).clamp(0, r) as usize;
    let (a, b) = (c(start), c(end.unwrap_or(r)));
    (a, b.max(a))
}

fn first_f64(t: &HostTensor) -> f64 {
    match &t.data {
        Data::F32(v) => v.first().map(|&x| x as f64),
        Data::I64(v) => v.first().map(|&x| x as f64),
    }
    .unwrap_or(0.0)
}

/// ONNX's element type code of bool.
const BOOL: i64 = 9;

fn cast(t: &HostTensor, to: DType, to_bool: bool) -> Data {
    match (to, &t.data) {
        (_, Data::I64(v)) if to_bool => Data::I64(v.iter().map(|&x| (x != 0) as i64).collect()),
        (_, Data::F32(v)) if to_bool => Data::I64(v.iter().map(|&x| (x != 0.0) as i64).collect()),
        (DType::I64, Data::I64(v)) => Data::I64(v.clone()),
        (DType::I64, Data::F32(v)) => Data::I64(v.iter().map(|&x| x as i64).collect()),
        (_, Data::F32(v)) => Data::F32(v.clone()),
        (_, Data::I64(v)) => Data::F32(v.iter().map(|&x| x as f32).collect()),
    }
}

impl GraphOp for ShapeMath {
    fn host_inputs(&self) -> &'static [usize] {
        match self {
            ShapeMath::ConstantOfShape { .. } => &[0],
            ShapeMath::Range => &[0, 1, 2],
            _ => &[],
        }
    }
    fn kind(&self) -> &'static str {
        match self {
            ShapeMath::Shape { .. } => "Shape",
            ShapeMath::Cast { .. } => "Cast",
            ShapeMath::CastLike => "CastLike",
            ShapeMath::ConstantOfShape { .. } => "ConstantOfShape",
            ShapeMath::Range => "Range",
        }
    }
    fn exact_ints(&self) -> bool {
        matches!(self, ShapeMath::Cast { .. } | ShapeMath::CastLike)
    }
    fn const_only(&self) -> bool {
        true
    }
    fn folds_from_shapes(&self) -> bool {
        matches!(self, ShapeMath::Shape { .. })
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        Ok(vec![match self {
            ShapeMath::Shape { start, end } => {
                let (a, b) = shape_range(*start, *end, cx.shape(0)?.len());
                (vec![b - a], DType::I64)
            }
            ShapeMath::Cast { to, .. } => (cx.shape(0)?.to_vec(), *to),
            ShapeMath::CastLike => (cx.shape(0)?.to_vec(), cx.input(1)?.dtype),
            ShapeMath::ConstantOfShape { value } => {
                let s = cx
                    .const_ints(0, "shape")?
                    .ok_or_else(|| cx.err("shape input is required"))?;
                (
                    s.iter().map(|&d| d.max(0) as usize).collect(),
                    value.dtype(),
                )
            }
            ShapeMath::Range => {
                let get = |i| -> Result<f64> {
                    cx.konst(i)
                        .map(first_f64)
                        .ok_or_else(|| cx.err("start, limit and delta must be constants"))
                };
                let (s, l, d) = (get(0)?, get(1)?, get(2)?);
                if d == 0.0 {
                    return Err(cx.err("delta 0"));
                }
                (
                    vec![((l - s) / d).ceil().max(0.0) as usize],
                    cx.input(0)?.dtype,
                )
            }
        }])
    }
    fn fold(&self, cx: &NodeCx) -> Result<Option<Vec<HostTensor>>> {
        let out = cx.out_shape(0).to_vec();
        let one = |data: Data| {
            Ok(Some(vec![HostTensor {
                shape: out.clone(),
                data,
            }]))
        };
        if let ShapeMath::Shape { start, end } = self {
            let s = cx.shape(0)?;
            let (a, b) = shape_range(*start, *end, s.len());
            let dims: Vec<i64> = s[a..b].iter().map(|&d| d as i64).collect();
            return one(Data::I64(dims));
        }
        // CastLike reads only its target's dtype.
        let n_data = match self {
            ShapeMath::CastLike => 1,
            _ => cx.inputs.len(),
        };
        let ins: Option<Vec<&HostTensor>> = (0..n_data).map(|i| cx.konst(i)).collect();
        let Some(ins) = ins else { return Ok(None) };
        let n: usize = out.iter().product();
        match self {
            ShapeMath::Shape { .. } => unreachable!("handled above"),
            ShapeMath::Cast { to, to_bool } => one(cast(ins[0], *to, *to_bool)),
            ShapeMath::CastLike => one(cast(ins[0], cx.out_dtype(0), false)),
            ShapeMath::ConstantOfShape { value } => one(match &value.data {
                Data::F32(v) => Data::F32(vec![v.first().copied().unwrap_or(0.0); n]),
                Data::I64(v) => Data::I64(vec![v.first().copied().unwrap_or(0); n]),
            }),
            ShapeMath::Range => {
                let (s, d) = (ins[0], ins[2]);
                one(match (&s.data, &d.data) {
                    (Data::I64(s), Data::I64(d)) => {
                        let (s0, d0) = (
                            s.first().copied().unwrap_or(0),
                            d.first().copied().unwrap_or(0),
                        );
                        Data::I64((0..n as i64).map(|k| s0 + k * d0).collect())
                    }
                    _ => {
                        let (s0, d0) = (first_f64(s) as f32, first_f64(d) as f32);
                        Data::F32((0..n).map(|k| s0 + k as f32 * d0).collect())
                    }
                })
            }
        }
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        use crate::ops::elementwise::Unary;
        let (to, to_bool) = match self {
            ShapeMath::Cast { to, to_bool } => (*to, *to_bool),
            ShapeMath::CastLike => (cx.out_dtype(0), false),
            _ => return self.no_kernel(cx),
        };
        let from = cx.input(0)?.dtype;
        if to_bool {
            return Ok(vec![Kernel::new(Unary::ToBool, [0])]);
        }
        if from == DType::F32 && to != DType::F32 {
            return Err(cx.err(format!(
                "a float32 tensor computed at run time cast to {}: GPU tensors are float32 (casts to float and bool run)",
                to.name()
            )));
        }
        // Float to float (float16 / float64 compute in float32), and bools or exact small
        // integers (f32 on the GPU) to float or int: a copy. CastLike's target is not read.
        Ok(vec![Kernel::new(Unary::Identity, [0])])
    }
}
