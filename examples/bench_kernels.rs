//! Kernel benchmark: median ms and GFLOP/s per kernel and shape on the current adapter.
//!
//! `cargo run --release --example bench_kernels [-- --samples N --filter TEXT]`
//!
//! GPU time comes from timestamp queries around a compute pass that repeats the op's dispatches
//! (where the adapter has TIMESTAMP_QUERY); wall time is submit-to-completion of one run.
use std::time::Instant;

use bevrt::internals::gpu::{Context, Profiler};
use bevrt::internals::ops::conv::{Conv2d, ConvKernel, Epilogue};
use bevrt::internals::ops::conv_transpose::{ConvTranspose2d, ConvTransposeKernel};
use bevrt::internals::ops::elementwise::{Binary, Unary};
use bevrt::internals::ops::matmul::MatMul;
use bevrt::internals::ops::Op;
use bevrt::tensor::{DType, GpuTensor, Tensor};

#[path = "bench_kernels/mem.rs"]
mod mem;
use clap::Parser;

#[derive(Parser)]
#[command(about = "Benchmark the conv / conv-transpose / matmul / elementwise kernels")]
struct Args {
    /// Timed samples per case (the median is printed).
    #[arg(long, default_value_t = 5)]
    samples: usize,
    /// Run only the cases whose name contains this text.
    #[arg(long)]
    filter: Option<String>,
}

struct Case {
    name: String,
    op: Box<dyn Op>,
    inputs: Vec<Vec<usize>>,
    flops: f64,
}

fn conv_case(ctx: &Context, name: &str, x: [usize; 4], w: [usize; 4], op: Conv2d) -> Case {
    let out = op.output_shape(&x, &w).expect("bench shapes are valid");
    let flops = 2.0 * (out.iter().product::<usize>() * w[1] * w[2] * w[3]) as f64;
    let mut inputs = vec![x.to_vec(), w.to_vec()];
    if op.bias {
        inputs.push(vec![w[0]]);
    }
    Case {
        name: format!("{name} {x:?} * {w:?} ({:?})", op.kernel_on(ctx, &x, &w)),
        op: Box::new(op),
        inputs,
        flops,
    }
}

fn cases(ctx: &Context) -> Vec<Case> {
    let relu = Epilogue::act(Unary::Relu);
    let same = Conv2d {
        pads: [1, 1, 1, 1],
        bias: true,
        epilogue: relu,
        ..Default::default()
    };
    let mut v = vec![
        conv_case(
            ctx,
            "conv3x3",
            [1, 64, 128, 256],
            [64, 64, 3, 3],
            same.clone(),
        ),
        conv_case(
            ctx,
            "conv3x3 k3",
            [1, 64, 128, 256],
            [64, 64, 3, 3],
            Conv2d {
                kernel: Some(ConvKernel::K3),
                ..same.clone()
            },
        ),
        conv_case(
            ctx,
            "conv3x3 row8",
            [1, 64, 128, 256],
            [64, 64, 3, 3],
            Conv2d {
                kernel: Some(ConvKernel::Row8),
                ..same.clone()
            },
        ),
        conv_case(
            ctx,
            "conv3x3 tiled4x4",
            [1, 64, 128, 256],
            [64, 64, 3, 3],
            Conv2d {
                kernel: Some(ConvKernel::Tiled),
                ..same.clone()
            },
        ),
        conv_case(
            ctx,
            "conv3x3 naive",
            [1, 64, 128, 256],
            [64, 64, 3, 3],
            Conv2d {
                kernel: Some(ConvKernel::Direct),
                ..same.clone()
            },
        ),
        conv_case(
            ctx,
            "conv3x3 s2",
            [1, 64, 128, 256],
            [128, 64, 3, 3],
            Conv2d {
                stride: [2, 2],
                ..same.clone()
            },
        ),
        conv_case(
            ctx,
            "conv3x3 s2 k3s2",
            [1, 64, 128, 256],
            [128, 64, 3, 3],
            Conv2d {
                stride: [2, 2],
                kernel: Some(ConvKernel::K3s2),
                ..same.clone()
            },
        ),
        conv_case(
            ctx,
            "conv3x3 s2 tiled4x4",
            [1, 64, 128, 256],
            [128, 64, 3, 3],
            Conv2d {
                stride: [2, 2],
                kernel: Some(ConvKernel::Tiled),
                ..same.clone()
            },
        ),
        conv_case(
            ctx,
            "conv3x3 16->16",
            [4, 16, 128, 256],
            [16, 16, 3, 3],
            same.clone(),
        ),
        conv_case(
            ctx,
            "conv1x1",
            [1, 64, 128, 256],
            [64, 64, 1, 1],
            Conv2d {
                bias: true,
                ..Default::default()
            },
        ),
        conv_case(
            ctx,
            "conv1x1 row8",
            [1, 64, 128, 256],
            [64, 64, 1, 1],
            Conv2d {
                bias: true,
                kernel: Some(ConvKernel::Row8),
                ..Default::default()
            },
        ),
        conv_case(
            ctx,
            "depthwise3x3",
            [1, 64, 128, 256],
            [64, 1, 3, 3],
            Conv2d {
                groups: 64,
                ..same.clone()
            },
        ),
    ];
    for (kernel, tag) in [
        (None, ""),
        (Some(ConvTransposeKernel::K2S2), " k2s2"),
        (Some(ConvTransposeKernel::Direct), " naive"),
    ] {
        let op = ConvTranspose2d {
            stride: [2, 2],
            bias: true,
            kernel,
            ..Default::default()
        };
        let (x, w) = ([1usize, 64, 64, 128], [64usize, 32, 2, 2]);
        let (out, pads) = op.resolve(&x, &w).expect("valid");
        let flops = 2.0 * (x.iter().product::<usize>() * w[1] * 4) as f64;
        let name = format!(
            "convT2x2s2{tag} {x:?} * {w:?} ({:?})",
            op.kernel_for(&w, out, pads, &x)
        );
        v.push(Case {
            name,
            op: Box::new(op),
            inputs: vec![x.to_vec(), w.to_vec(), vec![32]],
            flops,
        });
    }
    // The BEV decoder's upsampling: 3x3, stride 2, pads 1, output_padding 1.
    for (kernel, tag) in [
        (None, ""),
        (Some(ConvTransposeKernel::S2), " s2"),
        (Some(ConvTransposeKernel::Direct), " naive"),
    ] {
        let op = ConvTranspose2d {
            stride: [2, 2],
            pads: [1; 4],
            output_padding: [1, 1],
            bias: true,
            kernel,
            ..Default::default()
        };
        let (x, w) = ([1usize, 64, 64, 128], [64usize, 32, 3, 3]);
        let (out, pads) = op.resolve(&x, &w).expect("valid");
        let flops = 2.0 * (x.iter().product::<usize>() * w[1] * 9) as f64;
        let name = format!(
            "convT3x3s2{tag} {x:?} * {w:?} ({:?})",
            op.kernel_for(&w, out, pads, &x)
        );
        v.push(Case {
            name,
            op: Box::new(op),
            inputs: vec![x.to_vec(), w.to_vec(), vec![32]],
            flops,
        });
    }
    v.push(Case {
        name: "matmul 512^3".into(),
        op: Box::new(MatMul::default()),
        inputs: vec![vec![512, 512], vec![512, 512]],
        flops: 2.0 * 512f64.powi(3),
    });
    // Token projections (the shipped network's and a transformer's Linears: constant B, bias
    // row): matmul_sg (B fed) and the uniform-B kernels (B constant) on the same product.
    for (rows, k, n) in [
        (32768, 16, 48),
        (32768, 16, 32),
        (32768, 32, 16),
        (32768, 16, 16),
        (8192, 32, 96),
        (8192, 64, 32),
        (2048, 64, 192),
        (2048, 128, 64),
        (512, 128, 384),
        (512, 256, 128),
        (3136, 96, 384),
        (3136, 384, 96),
        (784, 384, 1152),
        (784, 384, 1536),
        (784, 1536, 384),
    ] {
        for const_b in [false, true] {
            v.push(Case {
                name: format!(
                    "token matmul [{rows}, {k}] x [{k}, {n}] + bias{}",
                    if const_b { " (const B)" } else { "" }
                ),
                op: Box::new(MatMul {
                    bias: true,
                    const_b,
                    ..Default::default()
                }),
                inputs: vec![vec![rows, k], vec![k, n], vec![n]],
                flops: 2.0 * (rows * k * n) as f64,
            });
        }
    }
    // Classifier heads (a Linear on one image or a few: matmul_gemv; `BEVRT_GEMV=0` gives the
    // kernel they took before, for an A/B run).
    for (rows, k, n) in [
        (1, 1280, 1000),
        (1, 576, 1024),
        (4, 1280, 1000),
        (8, 512, 1000),
    ] {
        v.push(Case {
            name: format!("classifier matmul [{rows}, {k}] x [{k}, {n}] + bias (const B)"),
            op: Box::new(MatMul {
                bias: true,
                const_b: true,
                ..Default::default()
            }),
            inputs: vec![vec![rows, k], vec![k, n], vec![n]],
            flops: 2.0 * (rows * k * n) as f64,
        });
    }
    let big = vec![1, 64, 128, 256];
    let n = big.iter().product::<usize>() as f64;
    v.push(Case {
        name: format!("relu {big:?}"),
        op: Box::new(Unary::Relu),
        inputs: vec![big.clone()],
        flops: n,
    });
    v.push(Case {
        name: format!("add {big:?}"),
        op: Box::new(Binary::Add),
        inputs: vec![big.clone(), big.clone()],
        flops: n,
    });
    v.push(Case {
        name: "add bias [1, 64, 1, 1]".to_string(),
        op: Box::new(Binary::Add),
        inputs: vec![big.clone(), vec![1, 64, 1, 1]],
        flops: n,
    });
    v
}

/// The convs users' models have (issue 17: MobileNet / EfficientNet / ConvNeXt depthwise
/// convs, the small-channel dense convs of a 10-channel camera U-Net, 1x1 convs next to the
/// matmul kernel on the same [HW, Cin] x [Cin, Cout] product) and the 64->64 reference case,
/// all named `user ...` so `--filter user` runs them together for same-run ratios.
fn user_conv_cases(ctx: &Context) -> Vec<Case> {
    let same = |k: usize, s: usize, d: usize, groups: usize| Conv2d {
        stride: [s, s],
        dilation: [d, d],
        pads: [d * (k - 1) / 2; 4],
        groups,
        bias: true,
        epilogue: Epilogue::act(Unary::Relu),
        ..Default::default()
    };
    let mut v = vec![conv_case(
        ctx,
        "user ref 3x3 64->64",
        [1, 64, 128, 256],
        [64, 64, 3, 3],
        same(3, 1, 1, 1),
    )];
    // A ResNet stem (7x7 stride 2, 3 -> 64 at 224) and the 4x4 stride-1 conv over its 12
    // space-to-depth channels that computes the same outputs (plus one column).
    v.push(conv_case(
        ctx,
        "user stem 7x7 s2 3->64",
        [1, 3, 224, 224],
        [64, 3, 7, 7],
        same(7, 2, 1, 1),
    ));
    v.push(conv_case(
        ctx,
        "user stem as 4x4 s1 12->64",
        [1, 12, 116, 116],
        [64, 12, 4, 4],
        Conv2d {
            bias: true,
            epilogue: Epilogue::act(Unary::Relu),
            ..Default::default()
        },
    ));
    // The shipped network's ConvTranspose stride-phase convs (2x2, pads right / bottom 1: the
    // input to the 4 phases' channels), on the 2x2 subgroup kernel and on row8.
    for (cin, h, w) in [(32, 32, 64), (64, 16, 32), (128, 8, 16)] {
        for (kernel, tag) in [(None, ""), (Some(ConvKernel::Row8), " row8")] {
            v.push(conv_case(
                ctx,
                &format!("user phases 2x2{tag}"),
                [1, cin, h, w],
                [4 * cin / 2, cin, 2, 2],
                Conv2d {
                    pads: [0, 0, 1, 1],
                    bias: true,
                    kernel,
                    ..Default::default()
                },
            ));
        }
    }
    // Depthwise: (k, stride, dilation, C, H, W), each with the generated kernel (the default)
    // and the direct grouped kernel it replaces.
    for (k, s, d, c, h, w) in [
        (3, 1, 1, 96, 56, 56),
        (3, 2, 1, 96, 56, 56),
        (5, 1, 1, 240, 28, 28),
        (5, 2, 1, 240, 28, 28),
        (7, 1, 1, 96, 56, 56),
        (3, 1, 1, 32, 128, 256),
        (3, 1, 2, 240, 28, 28),
        (5, 1, 1, 240, 14, 14),
        (7, 1, 1, 768, 7, 7),
    ] {
        for (kernel, tag) in [(None, ""), (Some(ConvKernel::Grouped), " grouped")] {
            v.push(conv_case(
                ctx,
                &format!("user dw{k}x{k} s{s} d{d}{tag}"),
                [1, c, h, w],
                [c, 1, k, k],
                Conv2d {
                    kernel,
                    ..same(k, s, d, c)
                },
            ));
        }
    }
    // regnet_y_400mf-style grouped conv: groups of 8 channels.
    for (kernel, tag) in [(None, ""), (Some(ConvKernel::Grouped), " grouped")] {
        v.push(conv_case(
            ctx,
            &format!("user group8 3x3{tag}"),
            [1, 104, 28, 28],
            [104, 8, 3, 3],
            Conv2d {
                kernel,
                ..same(3, 1, 1, 13)
            },
        ));
    }
    // Small-channel dense 3x3 convs at the camera resolution.
    for (cin, cout, s) in [
        (10, 16, 1),
        (3, 16, 2),
        (16, 16, 1),
        (16, 24, 1),
        (24, 16, 1),
    ] {
        v.push(conv_case(
            ctx,
            &format!("user small {cin}->{cout} s{s}"),
            [1, cin, 128, 256],
            [cout, cin, 3, 3],
            same(3, s, 1, 1),
        ));
    }
    // 1x1 convs and the matmul kernel on the same product.
    for (cin, cout, hw) in [(16, 96, 56), (96, 24, 56), (240, 40, 28), (64, 64, 128)] {
        v.push(conv_case(
            ctx,
            &format!("user 1x1 {cin}->{cout}"),
            [1, cin, hw, hw],
            [cout, cin, 1, 1],
            Conv2d {
                bias: true,
                ..Default::default()
            },
        ));
        let m = hw * hw;
        // The conv's own orientation (NCHW, N = 1): W [Cout, Cin] x X [Cin, HW], bias per row.
        v.push(Case {
            name: format!("user matmul [{cout}, {cin}] x [{cin}, {m}] + bias [{cout}, 1]"),
            op: Box::new(MatMul {
                bias: true,
                ..Default::default()
            }),
            inputs: vec![vec![cout, cin], vec![cin, m], vec![cout, 1]],
            flops: 2.0 * (m * cin * cout) as f64,
        });
        v.push(Case {
            name: format!("user matmul [{m}, {cin}] x [{cin}, {cout}]"),
            op: Box::new(MatMul::default()),
            inputs: vec![vec![m, cin], vec![cin, cout]],
            flops: 2.0 * (m * cin * cout) as f64,
        });
    }
    v
}

/// CPU seconds this process (lavapipe's worker threads included) has used, from /proc (Linux);
/// on a shared, busy machine it measures a kernel's cost better than wall time does.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Median GPU (timestamps; NaN without them), wall and CPU ms of one run of `op` on inputs of
/// `shapes` (deterministic pseudo-random data from `seed`).
struct Timing {
    gpu: f64,
    wall: f64,
    cpu: f64,
}

impl Timing {
    /// GPU time where the adapter has timestamps, else wall time.
    fn best(&self) -> f64 {
        if self.gpu.is_nan() {
            self.wall
        } else {
            self.gpu
        }
    }
}

fn random_inputs(
    ctx: &Context,
    shapes: &[Vec<usize>],
    seed: &mut u32,
) -> bevrt::Result<Vec<GpuTensor>> {
    shapes
        .iter()
        .map(|s| {
            let n: usize = s.iter().product();
            let data = (0..n)
                .map(|_| {
                    *seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (*seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
                })
                .collect();
            ctx.upload(&Tensor::new(s.clone(), data)?)
        })
        .collect()
}

fn time_op(
    ctx: &Context,
    prof: Option<&Profiler>,
    op: &dyn Op,
    shapes: &[Vec<usize>],
    samples: usize,
    seed: &mut u32,
) -> bevrt::Result<Timing> {
    let inputs = random_inputs(ctx, shapes, seed)?;
    let refs: Vec<_> = inputs.iter().collect();
    let in_shapes: Vec<&[usize]> = shapes.iter().map(|s| s.as_slice()).collect();
    let outs = op
        .output_shapes(&in_shapes)?
        .iter()
        .map(|s| ctx.empty(s, DType::F32))
        .collect::<bevrt::Result<Vec<_>>>()?;
    let out_refs: Vec<_> = outs.iter().collect();
    let prepared = op.prepare(ctx, &refs, &out_refs)?;
    ctx.run(&prepared.dispatches)?; // warm-up: pipeline, caches
    let mut wall = Vec::new();
    let mut gpu = Vec::new();
    let cpu0 = cpu_seconds();
    for _ in 0..samples.max(1) {
        let t = Instant::now();
        ctx.run(&prepared.dispatches)?;
        wall.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(p) = prof {
            gpu.push(ctx.run_timed(&prepared.dispatches, p)?);
        }
    }
    // Each sample runs the op twice (once timed by the wall clock, once by timestamps).
    let runs = samples.max(1) * if prof.is_some() { 2 } else { 1 };
    let cpu = match (cpu0, cpu_seconds()) {
        (Some(a), Some(b)) => (b - a) * 1e3 / runs as f64,
        _ => f64::NAN,
    };
    Ok(Timing {
        gpu: if gpu.is_empty() {
            f64::NAN
        } else {
            median(gpu)
        },
        wall: median(wall),
        cpu,
    })
}

fn main() -> bevrt::Result<()> {
    env_logger::init();
    let args = Args::parse();
    let ctx = Context::shared()?;
    println!("adapter: {}", ctx.describe());
    let prof = if ctx.has_timestamps() {
        Some(Profiler::new(&ctx, 1)?)
    } else {
        None
    };
    let mut seed = 1u32;
    let selected = |name: &str| {
        args.filter
            .as_ref()
            .is_none_or(|f| name.contains(f.as_str()))
    };
    let cases: Vec<Case> = cases(&ctx)
        .into_iter()
        .chain(user_conv_cases(&ctx))
        .filter(|c| selected(&c.name))
        .collect();
    if !cases.is_empty() {
        println!(
            "{:<70} {:>10} {:>10} {:>10} {:>9} {:>9} {:>11}",
            "kernel / shape", "gpu ms", "wall ms", "cpu ms", "GFLOP/s", "(wall)", "(per cpu-s)"
        );
    }
    for case in cases {
        let t = time_op(
            &ctx,
            prof.as_ref(),
            case.op.as_ref(),
            &case.inputs,
            args.samples,
            &mut seed,
        )?;
        println!(
            "{:<70} {:>10.3} {:>10.3} {:>10.1} {:>9.2} {:>9.2} {:>11.2}",
            case.name,
            t.gpu,
            t.wall,
            t.cpu,
            case.flops / t.best() / 1e6,
            case.flops / t.wall / 1e6,
            case.flops / t.cpu / 1e6
        );
    }
    mem::run(&ctx, prof.as_ref(), &selected, args.samples, &mut seed)
}
