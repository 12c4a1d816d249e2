//! ONNX GroupNormalization and InstanceNormalization (InstanceNormalization is group
//! normalisation with one group per channel): x [N, C, ...] normalised over each group's
//! channels and all spatial positions, then scaled and shifted per channel (opset 21, and
//! InstanceNormalization) or per group (GroupNormalization opset 18). Two dispatches: the
//! row statistics (one workgroup per (n, group)) into a scratch buffer, then the
//! elementwise normalisation.

use std::ops::Range;

use crate::error::{Error, Result};
use crate::gpu::{grid, Context};
use crate::ops::divide::{AxisMap, Division, PartOp};
use crate::ops::elementwise::vec4_run;
use crate::ops::norm::nc_input;
use crate::ops::{expect_inputs, params_bytes, shapes, Op, Prepared, Tensors};
use crate::shader;
use crate::tensor::{numel, shape_str, DType, Tensor};

const WG: u32 = 64;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupNorm {
    /// Groups the channels fall into; `None`: one per channel (InstanceNormalization).
    pub groups: Option<usize>,
    pub epsilon: f32,
    /// scale and bias hold one value per group (GroupNormalization opset 18) rather than one
    /// per channel.
    pub per_group: bool,
}

crate::wgsl_struct! {
    pub(crate) struct GroupNormParams {
        rows: u32,
        len: u32,
        spatial: u32,
        cpg: u32,
        groups: u32,
        eps: f32,
        _pad0: u32,
        _pad1: u32,
    }
}

/// (n, channels, groups, spatial) of a validated input.
struct Dims {
    n: usize,
    c: usize,
    groups: usize,
    spatial: usize,
}

impl GroupNorm {
    pub fn instance(epsilon: f32) -> GroupNorm {
        GroupNorm {
            groups: None,
            epsilon,
            per_group: false,
        }
    }
    fn op_name(&self) -> &'static str {
        if self.groups.is_none() {
            "InstanceNormalization"
        } else {
            "GroupNormalization"
        }
    }
    fn dims(&self, inputs: &[&[usize]]) -> Result<Dims> {
        let op = self.op_name();
        expect_inputs(op, inputs.len(), 3, 3)?;
        let x = inputs[0];
        nc_input(op, x)?;
        let c = x[1];
        let groups = self.groups.unwrap_or(c);
        if groups == 0 || c % groups != 0 {
            return Err(Error::invalid(
                op,
                format!("num_groups {groups} does not divide the {c} channels"),
            ));
        }
        let want = if self.per_group { groups } else { c };
        for (i, name) in [(1, "scale"), (2, "bias")] {
            if numel(inputs[i]) != want || inputs[i].len() != 1 {
                return Err(Error::shape(
                    op,
                    name,
                    format!("[{want}]"),
                    shape_str(inputs[i]),
                ));
            }
        }
        Ok(Dims {
            n: x[0],
            c,
            groups,
            spatial: numel(&x[2..]),
        })
    }
}

impl Op for GroupNorm {
    fn name(&self) -> &str {
        self.op_name()
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>> {
        self.dims(inputs)?;
        Ok(vec![inputs[0].to_vec()])
    }
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared> {
        let d = self.dims(&shapes(inputs))?;
        let rows = d.n * d.groups;
        let cpg = d.c / d.groups;
        let p = GroupNormParams {
            rows: rows as u32,
            len: (cpg * d.spatial) as u32,
            spatial: d.spatial as u32,
            cpg: cpg as u32,
            groups: d.groups as u32,
            eps: self.epsilon,
            _pad0: 0,
            _pad1: 0,
        };
        let stats = ctx.empty(&[rows, 2], DType::F32)?;
        // Whole vec4s per channel: the vec4 entries (a quarter of the loads), RUN vec4s of a
        // channel per invocation of the second pass.
        let v4 = d.spatial % 4 == 0;
        let (entry, run) = if v4 {
            ("main_v4", vec4_run(d.spatial))
        } else {
            ("main", 1)
        };
        // The statistics pass: 64 lanes share a group's values (vec4s on the vec4 entry).
        let len = cpg * d.spatial;
        let steps = len.div_ceil(if v4 { 256 } else { 64 });
        crate::ops::check_row_steps(ctx, self.op_name(), len, steps)?;
        let sp = ctx.pipeline(&shader!("group_norm_stats"), entry, &[])?;
        let s = ctx.dispatch(
            format!("{} stats", self.op_name()),
            &sp,
            &[inputs[0], &stats],
            &params_bytes(&p),
            grid(rows as u32),
        )?;
        let ap = ctx.pipeline(
            &shader!("group_norm"),
            entry,
            &[
                ("PER_GROUP", self.per_group as u32 as f64),
                ("RUN", run as f64),
            ],
        )?;
        let total = (rows * cpg * d.spatial / if v4 { 4 * run } else { 1 }) as u32;
        let a = ctx.dispatch(
            self.op_name(),
            &ap,
            &[inputs[0], inputs[1], inputs[2], &stats, outputs[0]],
            &params_bytes(&p),
            grid(total.div_ceil(WG)),
        )?;
        Ok(Prepared {
            dispatches: vec![s, a],
            keep: vec![stats],
        })
    }
    /// Batch and whole groups of channels divide, each piece a GroupNorm of its own groups;
    /// the scale and bias follow the channels (or the groups).
    fn divide(&self, inputs: &[&[usize]]) -> Option<Division> {
        let d = self.dims(inputs).ok()?;
        let per = d.c / d.groups;
        let mut div = Division::leading(&inputs[..1], 2)?;
        let param = match self.per_group {
            true => AxisMap::Scaled {
                axis: 1,
                num: 1,
                den: per,
            },
            false => AxisMap::Follow(1),
        };
        div.inputs.extend([vec![param], vec![param]]);
        div.granule = per;
        let op = *self;
        div.part = self.groups.map(|_| {
            Box::new(move |piece: &[Range<usize>]| {
                Box::new(GroupNorm {
                    groups: Some(piece[1].len() / per),
                    ..op
                }) as Box<dyn Op>
            }) as PartOp
        });
        Some(div)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.dims(&shapes(inputs))?;
        let (x, scale, bias) = (&inputs[0].data, &inputs[1].data, &inputs[2].data);
        let cpg = d.c / d.groups;
        let len = cpg * d.spatial;
        let mut y = vec![0f32; x.len()];
        for r in 0..d.n * d.groups {
            let row = &x[r * len..(r + 1) * len];
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / len as f64;
            let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / len as f64;
            let inv = 1.0 / (var + self.epsilon as f64).sqrt();
            let g = r % d.groups;
            for (k, &v) in row.iter().enumerate() {
                let c = if self.per_group {
                    g
                } else {
                    g * cpg + k / d.spatial
                };
                y[r * len + k] =
                    ((v as f64 - mean) * inv * scale[c] as f64 + bias[c] as f64) as f32;
            }
        }
        Ok(vec![Tensor {
            shape: inputs[0].shape.clone(),
            data: y,
        }])
    }
}

// ---- The graph nodes: ONNX `InstanceNormalization` and `GroupNormalization` ----

use crate::ops::node::{Built, GraphOp, Kernel, NodeCx, OnnxNode, Outputs};

impl GroupNorm {
    pub fn from_onnx(n: &OnnxNode) -> Built<GroupNorm> {
        let epsilon = n.attrs.float("epsilon", 1e-5);
        if !(epsilon >= 0.0) {
            return Err(format!("epsilon must be >= 0, not {epsilon}"));
        }
        if n.op_type == "InstanceNormalization" {
            return Ok(GroupNorm::instance(epsilon));
        }
        if !n.attrs.has("num_groups") {
            return Err("the num_groups attribute is required".into());
        }
        let g = n.attrs.int("num_groups", 0);
        if g < 1 {
            return Err(format!("num_groups must be >= 1, not {g}"));
        }
        let stash = n.attrs.int("stash_type", 1);
        if stash != 1 {
            n.unsupported(format!("stash_type {stash} (only 1 = float32)"));
        }
        Ok(GroupNorm {
            groups: Some(g as usize),
            epsilon,
            // Opset 18's scale and bias are per group; opset 21 made them per channel.
            per_group: n.opset < 21,
        })
    }
}

impl GraphOp for GroupNorm {
    fn kind(&self) -> &'static str {
        self.op_name()
    }
    fn infer(&mut self, cx: &NodeCx) -> Result<Outputs> {
        let shapes = (0..3).map(|i| cx.shape(i)).collect::<Result<Vec<_>>>()?;
        self.dims(&shapes).map_err(|e| cx.err(e.to_string()))?;
        Ok(vec![(shapes[0].to_vec(), DType::F32)])
    }
    fn lower(&self, _cx: &NodeCx) -> Result<Vec<Kernel>> {
        Ok(vec![Kernel::new(*self, 0..3)])
    }
}
