//! MaxPool and AveragePool (1 to 3 spatial dims, strides, dilations, asymmetric pads,
//! count_include_pad); output sizes come from the graph's shape inference (ceil_mode included).

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::ops::{dispatch_grid, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, Tensor};

const WG: u32 = 64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoolKind {
    Max,
    Average { count_include_pad: bool },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Pool {
    pub kind: PoolKind,
    pub kernel: Vec<usize>,
    pub strides: Vec<usize>,
    /// All begins, then all ends (ONNX order).
    pub pads: Vec<usize>,
    pub dilations: Vec<usize>,
    /// Output spatial size (ceil_mode is resolved by the caller).
    pub out_spatial: Vec<usize>,
}

/// The op's parameters padded to 3 spatial dims (leading 1s).
struct Dims {
    inp: [i32; 3],
    out: [i32; 3],
    k: [i32; 3],
    s: [i32; 3],
    pb: [i32; 3],
    pe: [i32; 3],
    d: [i32; 3],
}

impl Pool {
    fn dims(&self, x: &[usize]) -> Result<Dims> {
        let n = x.len().saturating_sub(2);
        let ok = (1..=3).contains(&n)
            && [
                self.kernel.len(),
                self.strides.len(),
                self.dilations.len(),
                self.out_spatial.len(),
            ]
            .iter()
            .all(|&l| l == n)
            && self.pads.len() == 2 * n;
        if !ok {
            return Err(Error::shape(
                "Pool",
                "input",
                format!(
                    "(N, C, 1 to 3 spatial dims) matching kernel {:?} / pads {:?}",
                    self.kernel, self.pads
                ),
                format!("{x:?}"),
            ));
        }
        let pad = |v: &[usize], fillv: i32| {
            let mut a = [fillv; 3];
            for i in 0..n {
                a[3 - n + i] = v[i] as i32;
            }
            a
        };
        Ok(Dims {
            inp: pad(&x[2..], 1),
            out: pad(&self.out_spatial, 1),
            k: pad(&self.kernel, 1),
            s: pad(&self.strides, 1),
            pb: pad(&self.pads[..n], 0),
            pe: pad(&self.pads[n..], 0),
            d: pad(&self.dilations, 1),
        })
    }
}

crate::wgsl_struct! {
    pub(crate) struct PoolParams {
        n: u32,
        include_pad: u32,
        _p: [u32; 2],
        in_size: [i32; 4],
        out_size: [i32; 4],
        kernel: [i32; 4],
        stride: [i32; 4],
        pad_begin: [i32; 4],
        pad_end: [i32; 4],
        dilation: [i32; 4],
    }
}

fn v4(a: [i32; 3]) -> [i32; 4] {
    [a[0], a[1], a[2], 0]
}

impl Op for Pool {
    fn name(&self) -> &str {
        match self.kind {
            PoolKind::Max => "MaxPool",
            PoolKind::Average { .. } => "AveragePool",
        }
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        crate::ops::expect_inputs(self.name(), inputs.len(), 1, 1)?;
        self.dims(inputs[0])?;
        let mut out = inputs[0][..2].to_vec();
        out.extend(&self.out_spatial);
        Ok(vec![out])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let d = self.dims(&inputs[0].shape)?;
        let n = outputs[0].numel() as u32;
        let p = PoolParams {
            n,
            include_pad: matches!(
                self.kind,
                PoolKind::Average {
                    count_include_pad: true
                }
            ) as u32,
            _p: [0; 2],
            in_size: v4(d.inp),
            out_size: v4(d.out),
            kernel: v4(d.k),
            stride: v4(d.s),
            pad_begin: v4(d.pb),
            pad_end: v4(d.pe),
            dilation: v4(d.d),
        };
        let max = matches!(self.kind, PoolKind::Max) as u32;
        let consts = [
            ("MAX", max as f64),
            ("KZ", d.k[0] as f64),
            ("KY", d.k[1] as f64),
            ("KX", d.k[2] as f64),
        ];
        let pipe = ctx.pipeline(&shader!("pool"), "main", &consts)?;
        let (x, y) = (inputs[0], outputs[0]);
        dispatch_grid(ctx, self.name(), &pipe, &[x, y], &p, n.div_ceil(WG)).map(Prepared::one)
    }
    fn divide(&self, inputs: &[&[usize]]) -> Option<crate::ops::divide::Division> {
        crate::ops::divide::Division::leading(inputs, 2)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let d = self.dims(&x.shape)?;
        let out_shape = self.output_shapes(&[&x.shape])?.remove(0);
        let planes = x.shape[0] * x.shape[1];
        let isz = (d.inp[0] * d.inp[1] * d.inp[2]) as usize;
        let mut data = Vec::with_capacity(numel(&out_shape));
        let include = matches!(
            self.kind,
            PoolKind::Average {
                count_include_pad: true
            }
        );
        for pl in 0..planes {
            for oz in 0..d.out[0] {
                for oy in 0..d.out[1] {
                    for ox in 0..d.out[2] {
                        let (mut best, mut acc, mut cnt, mut found) =
                            (f32::MIN, 0f64, 0usize, false);
                        for kz in 0..d.k[0] {
                            for ky in 0..d.k[1] {
                                for kx in 0..d.k[2] {
                                    let c = [
                                        oz * d.s[0] - d.pb[0] + kz * d.d[0],
                                        oy * d.s[1] - d.pb[1] + ky * d.d[1],
                                        ox * d.s[2] - d.pb[2] + kx * d.d[2],
                                    ];
                                    if (0..3).all(|i| c[i] >= 0 && c[i] < d.inp[i]) {
                                        let v = x.data[pl * isz
                                            + ((c[0] * d.inp[1] + c[1]) * d.inp[2] + c[2])
                                                as usize];
                                        if !found || v > best {
                                            best = v;
                                        }
                                        found = true;
                                        acc += v as f64;
                                        cnt += 1;
                                    } else if include
                                        && (0..3)
                                            .all(|i| c[i] >= -d.pb[i] && c[i] < d.inp[i] + d.pe[i])
                                    {
                                        cnt += 1;
                                    }
                                }
                            }
                        }
                        data.push(match self.kind {
                            PoolKind::Max => best,
                            PoolKind::Average { .. } => (acc / cnt.max(1) as f64) as f32,
                        });
                    }
                }
            }
        }
        Ok(vec![Tensor {
            shape: out_shape,
            data,
        }])
    }
}

// ---- The graph node: ONNX MaxPool, AveragePool, GlobalAveragePool ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};
use crate::ops::reduce::Reduce;
use crate::ops::window::{AutoPad, Window};
use crate::tensor::DType;

#[derive(Clone, Debug, PartialEq)]
pub enum PoolNode {
    Window {
        kind: PoolKind,
        w: Window,
        ceil_mode: bool,
    },
    GlobalAverage,
}

impl PoolNode {
    pub fn from_onnx(n: &OnnxNode) -> Built<PoolNode> {
        let kind = match n.op_type {
            "GlobalAveragePool" => return Ok(PoolNode::GlobalAverage),
            "MaxPool" => {
                if n.attrs.int("storage_order", 0) != 0 && n.n_outputs > 1 {
                    n.unsupported("storage_order=1 with the Indices output");
                }
                PoolKind::Max
            }
            "AveragePool" => PoolKind::Average {
                count_include_pad: n.flag("count_include_pad"),
            },
            other => return Err(format!("{other} is not a pool")),
        };
        Ok(PoolNode::Window {
            kind,
            w: Window::from_onnx(n),
            ceil_mode: n.flag("ceil_mode"),
        })
    }
}

impl GraphOp for PoolNode {
    fn kind(&self) -> &'static str {
        match self {
            PoolNode::Window {
                kind: PoolKind::Max,
                ..
            } => "MaxPool",
            PoolNode::Window { .. } => "AveragePool",
            PoolNode::GlobalAverage => "GlobalAveragePool",
        }
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let x = cx.shape(0)?;
        if x.len() < 3 {
            return Err(cx.err(format!("input {x:?} must be (N, C, spatial...)")));
        }
        let mut out = x[..2].to_vec();
        match self {
            PoolNode::Window { w, ceil_mode, .. } => {
                w.resolve(cx, &x[2..], None, false)?;
                out.extend(w.pool_out(cx, &x[2..], *ceil_mode)?);
                w.auto_pad = AutoPad::NotSet;
            }
            PoolNode::GlobalAverage => out.extend(std::iter::repeat_n(1, x.len() - 2)),
        }
        Ok(vec![(out, DType::F32)])
    }
    fn lower(&self, cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![match self {
            PoolNode::Window { kind, w, .. } => {
                let p = Pool {
                    kind: *kind,
                    kernel: w.kernel_shape.clone(),
                    strides: w.strides.clone(),
                    pads: w.pads.clone(),
                    dilations: w.dilations.clone(),
                    out_spatial: cx.out_shape(0)[2..].to_vec(),
                };
                Kernel::new(p, [0])
            }
            PoolNode::GlobalAverage => {
                let r = cx.shape(0)?.len();
                let op = Reduce::mean((2..r).collect(), true);
                Kernel::new(op, [0])
            }
        }])
    }
}
