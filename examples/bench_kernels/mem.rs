//! The memory-bound cases of bench_kernels (issue 17, `--filter mem`): GB/s for each op next to
//! a plain buffer copy on the same adapter, in the same run. Bytes count every input read once
//! and every output written once (what an ideal kernel moves).
use std::time::Instant;

use bevrt::internals::gpu::{Context, Profiler};
use bevrt::internals::ops::concat::Concat;
use bevrt::internals::ops::elementwise::{Binary, Unary};
use bevrt::internals::ops::group_norm::GroupNorm;
use bevrt::internals::ops::layout::{Gather, StridedCopy};
use bevrt::internals::ops::norm::LayerNorm;
use bevrt::internals::ops::reduce::{Reduce, ReduceKind};
use bevrt::internals::ops::resize::{CoordMode, NearestMode, Resize, ResizeMode};
use bevrt::internals::ops::softmax::Softmax;
use bevrt::internals::ops::{Op, Prepared, Tensors};
use bevrt::tensor::{DType, Tensor};

use crate::{cpu_seconds, median, time_op, Timing};

/// 8 MB of f32 (a 64-channel 128x256 map) and 1.2 MB (96 channels at 56x56).
const BIG: [usize; 4] = [1, 64, 128, 256];
const SMALL: [usize; 4] = [1, 96, 56, 56];

struct MemCase {
    name: String,
    op: Box<dyn Op>,
    inputs: Vec<Vec<usize>>,
}

fn case(name: impl Into<String>, op: impl Op + 'static, inputs: &[&[usize]]) -> MemCase {
    MemCase {
        name: format!("mem {}", name.into()),
        op: Box::new(op),
        inputs: inputs.iter().map(|s| s.to_vec()).collect(),
    }
}

/// Several ops run one after another, op k reading the previous op's output (a chain of
/// dispatches, e.g. unfused unary ops) or, with `fan_out`, each reading the input and writing
/// its own output (Split's parts).
struct Seq {
    name: &'static str,
    ops: Vec<Box<dyn Op>>,
    fan_out: bool,
}

impl Seq {
    fn shapes(&self, x: &[usize]) -> bevrt::Result<Vec<Vec<usize>>> {
        let mut cur = x.to_vec();
        let mut out = Vec::new();
        for op in &self.ops {
            let s = op.output_shapes(&[&cur])?.remove(0);
            if !self.fan_out {
                cur = s.clone();
            }
            out.push(s);
        }
        Ok(out)
    }
}

impl Op for Seq {
    fn name(&self) -> &str {
        self.name
    }
    fn output_shapes(&self, inputs: &[&[usize]]) -> bevrt::Result<Vec<Vec<usize>>> {
        let all = self.shapes(inputs[0])?;
        Ok(if self.fan_out {
            all
        } else {
            vec![all.last().cloned().unwrap_or_default()]
        })
    }
    fn prepare(
        &self,
        ctx: &Context,
        inputs: &Tensors,
        outputs: &Tensors,
    ) -> bevrt::Result<Prepared> {
        let shapes = self.shapes(&inputs[0].shape)?;
        let mut prepared = Prepared::default();
        // A chain's intermediates (every output but the last).
        let temps = if self.fan_out {
            Vec::new()
        } else {
            shapes[..shapes.len() - 1]
                .iter()
                .map(|s| ctx.empty(s, DType::F32))
                .collect::<bevrt::Result<Vec<_>>>()?
        };
        for (k, op) in self.ops.iter().enumerate() {
            let (src, dst) = if self.fan_out {
                (inputs[0], outputs[k])
            } else {
                (
                    if k == 0 { inputs[0] } else { &temps[k - 1] },
                    temps.get(k).unwrap_or(outputs[0]),
                )
            };
            let p = op.prepare(ctx, &[src], &[dst])?;
            prepared.dispatches.extend(p.dispatches);
            prepared.keep.extend(p.keep);
        }
        prepared.keep.extend(temps);
        Ok(prepared)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> bevrt::Result<Vec<Tensor>> {
        let mut outs = Vec::new();
        let mut cur = inputs[0].clone();
        for op in &self.ops {
            let y = op
                .cpu(&[if self.fan_out { inputs[0] } else { &cur }])?
                .remove(0);
            if !self.fan_out {
                cur = y.clone();
            }
            outs.push(y);
        }
        Ok(if self.fan_out { outs } else { vec![cur] })
    }
}

fn transpose(perm: &[usize]) -> StridedCopy {
    StridedCopy::Transpose {
        perm: perm.to_vec(),
    }
}

/// A slice of `x` on `axis`: [start, start + len).
fn slice(x: &[usize], axis: usize, start: usize, len: usize) -> StridedCopy {
    let mut starts = vec![0; x.len()];
    starts[axis] = start as i64;
    let mut out = x.to_vec();
    out[axis] = len;
    StridedCopy::Slice {
        starts,
        steps: vec![1; x.len()],
        out,
    }
}

fn split(x: &[usize], axis: usize, parts: usize) -> Seq {
    let len = x[axis] / parts;
    Seq {
        name: "Split",
        ops: (0..parts)
            .map(|k| Box::new(slice(x, axis, k * len, len)) as Box<dyn Op>)
            .collect(),
        fan_out: true,
    }
}

fn resize(mode: ResizeMode, x: &[usize], factor: usize) -> Resize {
    let mut out = x.to_vec();
    let r = out.len();
    out[r - 2] *= factor;
    out[r - 1] *= factor;
    let coord = match mode {
        ResizeMode::Nearest => CoordMode::Asymmetric,
        _ => CoordMode::HalfPixel,
    };
    Resize::to_shape(mode, (coord, NearestMode::Floor), x, &out)
}

fn gn(groups: Option<usize>) -> GroupNorm {
    GroupNorm {
        groups,
        epsilon: 1e-5,
        per_group: false,
    }
}

fn mem_cases() -> Vec<MemCase> {
    let (b, s) = (&BIG[..], &SMALL[..]);
    let ln = LayerNorm {
        axis: -1,
        epsilon: 1e-5,
    };
    let half = [1, 32, 128, 256];
    let half_w = [1, 64, 128, 128];
    let chain = Seq {
        name: "UnaryChain",
        ops: vec![
            Box::new(Unary::Sigmoid),
            Box::new(Unary::Affine {
                alpha: 2.0,
                beta: -1.0,
            }),
            Box::new(Unary::Relu),
        ],
        fan_out: false,
    };
    let reduce = |kind, axes: &[usize]| Reduce {
        kind,
        axes: axes.to_vec(),
        keepdims: true,
    };
    // Swin window partition: [B, C, H/8, 8, W/8, 8] -> [B, H/8, W/8, 8, 8, C].
    let win = [1, 64, 16, 8, 32, 8];
    let table = [8192, 256];
    let rows: Vec<i64> = (0..4096).map(|i| (i * 7919 % 8192) as i64).collect();
    vec![
        case(format!("add {b:?} + {b:?}"), Binary::Add, &[b, b]),
        case(format!("mul {s:?} * {s:?}"), Binary::Mul, &[s, s]),
        case(format!("add {b:?} + scalar [1]"), Binary::Add, &[b, &[1]]),
        case(
            format!("mul {b:?} * [1, 64, 1, 1]"),
            Binary::Mul,
            &[b, &[1, 64, 1, 1]],
        ),
        case(
            format!("mul {s:?} * [1, 96, 1, 1]"),
            Binary::Mul,
            &[s, &[1, 96, 1, 1]],
        ),
        case(format!("add {b:?} + row [256]"), Binary::Add, &[b, &[256]]),
        case(
            "add [1, 64, 1, 256] + [1, 1, 128, 1]",
            Binary::Add,
            &[&[1, 64, 1, 256], &[1, 1, 128, 1]],
        ),
        case(
            "sub [1, 64, 128, 1] - [1, 64, 128, 256]",
            Binary::Sub,
            &[&[1, 64, 128, 1], b],
        ),
        case(format!("sigmoid {b:?}"), Unary::Sigmoid, &[b]),
        case(format!("unary chain x3 {b:?} (3 dispatches)"), chain, &[b]),
        case(format!("softmax {b:?} axis -1"), Softmax::new(-1), &[b]),
        case(format!("softmax {b:?} axis 1"), Softmax::new(1), &[b]),
        case(
            format!("logsoftmax {b:?} axis -1"),
            Softmax {
                log: true,
                ..Softmax::new(-1)
            },
            &[b],
        ),
        case(
            format!("logsoftmax {s:?} axis 2"),
            Softmax {
                log: true,
                ..Softmax::new(2)
            },
            &[s],
        ),
        case(
            "layernorm [8192, 256] axis -1",
            ln,
            &[&[8192, 256], &[256], &[256]],
        ),
        case(
            "layernorm [3136, 96] axis -1",
            ln,
            &[&[3136, 96], &[96], &[96]],
        ),
        case(format!("instancenorm {b:?}"), gn(None), &[b, &[64], &[64]]),
        case(
            format!("groupnorm 8 {b:?}"),
            gn(Some(8)),
            &[b, &[64], &[64]],
        ),
        case(
            format!("transpose {b:?} NCHW->NHWC"),
            transpose(&[0, 2, 3, 1]),
            &[b],
        ),
        case(
            "transpose [1, 128, 256, 64] NHWC->NCHW",
            transpose(&[0, 3, 1, 2]),
            &[&[1, 128, 256, 64]],
        ),
        case(
            format!("transpose {b:?} swap HW"),
            transpose(&[0, 1, 3, 2]),
            &[b],
        ),
        case(
            format!("transpose {s:?} NCHW->NHWC"),
            transpose(&[0, 2, 3, 1]),
            &[s],
        ),
        case(
            format!("transpose {win:?} window partition"),
            transpose(&[0, 2, 4, 3, 5, 1]),
            &[&win],
        ),
        case(
            "gather [8192, 256] axis 0, 4096 rows",
            Gather {
                axis: 0,
                indices: rows,
                indices_shape: vec![4096],
            },
            &[&table],
        ),
        case(
            format!("gather {b:?} axis 2, scalar index"),
            Gather {
                axis: 2,
                indices: vec![5],
                indices_shape: vec![],
            },
            &[b],
        ),
        case(format!("slice {b:?} C 0..32"), slice(b, 1, 0, 32), &[b]),
        case(format!("slice {b:?} W 0..128"), slice(b, 3, 0, 128), &[b]),
        case(format!("slice {s:?} W 1..55"), slice(s, 3, 1, 54), &[s]),
        case(format!("split {b:?} C in 2"), split(b, 1, 2), &[b]),
        case(format!("split {b:?} W in 2"), split(b, 3, 2), &[b]),
        case(
            format!("concat 2 x {half:?} on C"),
            Concat { axis: 1 },
            &[&half, &half],
        ),
        case(
            format!("concat 2 x {half_w:?} on W"),
            Concat { axis: 3 },
            &[&half_w, &half_w],
        ),
        case(
            format!("reducemean {b:?} axis -1"),
            reduce(ReduceKind::Mean, &[3]),
            &[b],
        ),
        case(
            format!("reducesum {b:?} axis 1"),
            reduce(ReduceKind::Sum, &[1]),
            &[b],
        ),
        case(
            format!("reducemean {b:?} axes 2,3 (GAP)"),
            reduce(ReduceKind::Mean, &[2, 3]),
            &[b],
        ),
        case(
            format!("reducesum {s:?} axis 2"),
            reduce(ReduceKind::Sum, &[2]),
            &[s],
        ),
        case(
            "resize nearest 2x [1, 64, 64, 128]",
            resize(ResizeMode::Nearest, &[1, 64, 64, 128], 2),
            &[&[1, 64, 64, 128]],
        ),
        case(
            "resize linear 2x [1, 64, 64, 128]",
            resize(ResizeMode::Linear, &[1, 64, 64, 128], 2),
            &[&[1, 64, 64, 128]],
        ),
        // SegFormer-B0's decoder at 256x512: its 1/16 and 1/32 maps up to 1/4.
        case(
            "resize linear 4x [1, 256, 16, 32]",
            resize(ResizeMode::Linear, &[1, 256, 16, 32], 4),
            &[&[1, 256, 16, 32]],
        ),
        case(
            "resize linear 8x [1, 256, 8, 16]",
            resize(ResizeMode::Linear, &[1, 256, 8, 16], 8),
            &[&[1, 256, 8, 16]],
        ),
    ]
}

/// Bytes an ideal kernel moves: every input read once, every output written once (for a chain
/// of dispatches, each dispatch's).
fn bytes(case: &MemCase) -> bevrt::Result<f64> {
    let shapes: Vec<&[usize]> = case.inputs.iter().map(|s| s.as_slice()).collect();
    let elems = |v: &[&[usize]]| v.iter().map(|s| s.iter().product::<usize>()).sum::<usize>();
    let outs = case.op.output_shapes(&shapes)?;
    let outs: Vec<&[usize]> = outs.iter().map(|s| s.as_slice()).collect();
    Ok(4.0
        * match case.op.name() {
            "UnaryChain" => 3 * (elems(&shapes) + elems(&outs)),
            // Only the gathered / sliced part is read.
            "Gather" | "Slice" | "Split" => 2 * elems(&outs),
            _ => elems(&shapes) + elems(&outs),
        } as f64)
}

/// Wall ms of `encoder.copy_buffer_to_buffer` of `n` f32 (submit to completion; the copy has no
/// compute pass for timestamps) and CPU ms per copy.
fn time_buffer_copy(ctx: &Context, n: usize, samples: usize) -> bevrt::Result<(f64, f64)> {
    let src = ctx.upload(&Tensor::new(vec![n], vec![1.0; n])?)?;
    let dst = ctx.empty(&[n], DType::F32)?;
    let copy = || -> bevrt::Result<()> {
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.copy_buffer_to_buffer(src.buffer(), 0, dst.buffer(), 0, (n * 4) as u64);
        ctx.queue.submit([enc.finish()]);
        ctx.wait()
    };
    copy()?;
    let cpu0 = cpu_seconds();
    let mut wall = Vec::new();
    for _ in 0..samples.max(1) {
        let t = Instant::now();
        copy()?;
        wall.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let cpu = match (cpu0, cpu_seconds()) {
        (Some(a), Some(b)) => (b - a) * 1e3 / samples.max(1) as f64,
        _ => f64::NAN,
    };
    Ok((median(wall), cpu))
}

/// Runs the selected memory-bound cases; the copies run whenever any case does (the reference).
pub fn run(
    ctx: &Context,
    prof: Option<&Profiler>,
    selected: &dyn Fn(&str) -> bool,
    samples: usize,
    seed: &mut u32,
) -> bevrt::Result<()> {
    let cases: Vec<MemCase> = mem_cases()
        .into_iter()
        .filter(|c| selected(&c.name))
        .collect();
    if cases.is_empty() {
        return Ok(());
    }
    println!(
        "\n{:<62} {:>9} {:>9} {:>8} {:>8} {:>8} {:>10} {:>7} {:>7}",
        "memory-bound kernel / shape",
        "gpu ms",
        "wall ms",
        "cpu ms",
        "MB",
        "GB/s",
        "GB/cpu-s",
        "% copy",
        "(cpu-s)"
    );
    // GB/s from GPU time (wall time without timestamps) and GB per CPU-second, each also as a
    // share of the copy kernel's (the CPU-second share is the stable one on a busy machine).
    let row = |name: &str, t: &Timing, mb: f64, copy: (f64, f64)| {
        let rate = (mb / t.best(), mb / t.cpu);
        println!(
            "{:<62} {:>9.3} {:>9.3} {:>8.1} {:>8.1} {:>8.2} {:>10.2} {:>6.0}% {:>6.0}%",
            name,
            t.gpu,
            t.wall,
            t.cpu,
            mb,
            rate.0,
            rate.1,
            100.0 * rate.0 / copy.0,
            100.0 * rate.1 / copy.1
        );
        rate
    };
    // The reference: the vec4 copy kernel (Unary Identity) over the big map, with 3x the
    // samples (every row is compared with it).
    let n: usize = BIG.iter().product();
    let copy = case(
        format!("copy kernel (vec4) {BIG:?}"),
        Unary::Identity,
        &[&BIG],
    );
    let t = time_op(ctx, prof, copy.op.as_ref(), &copy.inputs, 3 * samples, seed)?;
    let copy_mb = bytes(&copy)? / 1e6;
    let copy_rate = row(&copy.name, &t, copy_mb, (f64::NAN, f64::NAN));
    let (wall, cpu) = time_buffer_copy(ctx, n, 3 * samples)?;
    let t = Timing {
        gpu: f64::NAN,
        wall,
        cpu,
    };
    row(
        &format!("mem copy_buffer_to_buffer {BIG:?} (wall)"),
        &t,
        copy_mb,
        copy_rate,
    );
    for c in cases {
        let t = time_op(ctx, prof, c.op.as_ref(), &c.inputs, samples, seed)?;
        row(&c.name, &t, bytes(&c)? / 1e6, copy_rate);
    }
    Ok(())
}
