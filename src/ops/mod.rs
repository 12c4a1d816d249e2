//! GPU ops, one file per op family. Each file holds, side by side:
//! - the op's attributes as a struct, with its **shape rule** (validation included: a bad call
//!   returns `Error::Shape` naming the op, the tensor and the expected shape, never panics);
//! - the **kernel choice and dispatch** (`prepare`): pipelines and bind groups are made once
//!   here, so running a prepared op only records its dispatches;
//! - the **CPU twin** (`cpu`): a plain Rust reference the tests compare against.
//!
//! The shaders live in `shaders/<op>*.wgsl` (composed by `gpu::wgsl`: `#include` of the
//! shared parts under `shaders/common/` and of the Rust-made parts in [`wgsl_parts`]); the
//! generated kernels next to their op (`conv_gen.rs`, `matmul_gen.rs`,
//! `token_attention_gen.rs`). [`all_shaders`] lists every shader the runtime can compile.

use crate::error::{Error, Result};
use crate::gpu::wgsl::WgslStruct;
use std::sync::Arc;

use crate::gpu::{grid, Context, Dispatch, Pipeline, Shader};
use crate::tensor::{numel, shape_str, DType, GpuTensor, Tensor};

pub mod argmax;
pub mod attention;
pub mod concat;
pub mod conv;
mod conv_gen;
mod conv_im2col;
pub mod conv_transpose;
pub mod cumsum;
pub mod depth_to_space;
pub mod divide;
pub mod einsum;
pub mod elementwise;
pub mod fused_elementwise;
pub mod gather_elements;
pub mod group_norm;
pub mod layout;
pub mod lp_norm;
pub mod matmul;
mod matmul_gen;
pub mod node;
pub mod norm;
pub mod one_hot;
pub mod pad;
pub mod pool;
pub mod reduce;
pub mod resize;
pub mod scatter;
pub mod select;
pub mod shape_math;
pub mod softmax;
pub mod tile;
pub mod token_attention;
mod token_attention_gen;
pub mod topk;
pub mod trilu;
pub mod view;
pub mod warp;
pub mod window;

/// What `prepare` hands back: the dispatches to record, in order, and any GPU tensors they need
/// kept alive (prepacked weights, scratch space).
#[derive(Default)]
pub struct Prepared {
    pub dispatches: Vec<Dispatch>,
    pub keep: Vec<GpuTensor>,
}

impl Prepared {
    pub fn one(d: Dispatch) -> Prepared {
        Prepared::keeping(d, Vec::new())
    }
    /// One dispatch and the tensors it reads that only the plan holds (uploaded indices).
    pub fn keeping(d: Dispatch, keep: Vec<GpuTensor>) -> Prepared {
        Prepared {
            dispatches: vec![d],
            keep,
        }
    }
}

/// The dispatch almost every kernel makes: `pipeline` over `buffers` with `params` as its
/// uniform, `groups` workgroups folded into a grid by [`grid`] (the shaders' linear index).
pub fn dispatch_grid<P: bytemuck::Pod>(
    ctx: &Context,
    label: impl Into<String>,
    pipeline: &Arc<Pipeline>,
    buffers: &[&GpuTensor],
    params: &P,
    groups: u32,
) -> Result<Dispatch> {
    ctx.dispatch(
        label,
        pipeline,
        buffers,
        &params_bytes(params),
        grid(groups),
    )
}

/// [`dispatch_grid`] of the kernels that read `inputs[0]` and write `outputs[0]`, as the one
/// dispatch of a `prepare`.
pub fn dispatch_io<P: bytemuck::Pod>(
    ctx: &Context,
    label: &str,
    pipeline: &Arc<Pipeline>,
    (inputs, outputs): (&Tensors, &Tensors),
    params: &P,
    groups: u32,
) -> Result<Prepared> {
    dispatch_grid(
        ctx,
        label,
        pipeline,
        &[inputs[0], outputs[0]],
        params,
        groups,
    )
    .map(Prepared::one)
}

/// The CPU twin of a one-input op: `data(x)` in the shape the op's rule gives (checked first).
pub fn cpu_one(
    op: &dyn Op,
    inputs: &[&Tensor],
    data: impl FnOnce(&Tensor) -> Result<Vec<f32>>,
) -> Result<Vec<Tensor>> {
    let x = inputs[0];
    let shape = op.output_shapes(&[&x.shape])?.remove(0);
    Ok(vec![Tensor {
        data: data(x)?,
        shape,
    }])
}

/// Anything with a shape, so that the shape helpers take GPU and CPU tensors alike.
pub trait Shaped {
    fn shape(&self) -> &[usize];
}

impl Shaped for GpuTensor {
    fn shape(&self) -> &[usize] {
        &self.shape
    }
}

impl Shaped for Tensor {
    fn shape(&self) -> &[usize] {
        &self.shape
    }
}

/// The shapes of `tensors`: what `prepare` and `cpu` hand `output_shapes` to validate them.
pub fn shapes<'a, T: Shaped>(tensors: &[&'a T]) -> Vec<&'a [usize]> {
    tensors.iter().map(|t| t.shape()).collect()
}

/// Tensors as `prepare` is handed them (its inputs, its outputs), in the op's order; named so
/// that every op's `prepare` signature reads as one line.
pub type Tensors<'a> = [&'a GpuTensor];

/// The interface every GPU op implements; the graph executor drives ops through it.
pub trait Op {
    /// Op name used in errors and profiles, e.g. `Conv`.
    fn name(&self) -> &str;

    /// Output shapes for the given input shapes, or an error naming the bad tensor.
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>>;

    /// Element type of output `i` (f32 unless the op says otherwise).
    fn output_dtype(&self, _i: usize) -> DType {
        DType::F32
    }

    /// Builds the dispatches that compute `outputs` from `inputs` (called once per plan).
    fn prepare(&self, ctx: &Context, inputs: &Tensors, outputs: &Tensors) -> Result<Prepared>;

    /// The CPU reference. Index outputs (argmax) are returned as exact f32 values.
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>>;

    /// Interchangeable kernels for these input shapes on this adapter, for the autotune
    /// (`gpu::autotune`): a signature naming the op, its attributes and shapes, and each
    /// variant by name, the one the op would pick first. None (the default) when there is no
    /// choice to make.
    fn variants(&self, _ctx: &Context, _inputs: &[&[usize]]) -> Option<Variants> {
        None
    }

    /// How the op's work divides into pieces of its output, for a tensor over the adapter's
    /// storage-binding limit ([`divide`]). None (the default): it does not divide.
    fn divide(&self, _inputs: &[&[usize]]) -> Option<divide::Division> {
        None
    }
}

/// `Op::variants`: (signature, [(variant name, the op forced to it)]).
pub type Variants = (String, Vec<(String, Box<dyn Op + Send + Sync>)>);

/// Runs an op once on GPU tensors: allocates outputs from the pool, prepares, runs, waits.
/// Convenient for tests and one-off calls; plans prepare once and reuse.
pub fn run(ctx: &Context, op: &dyn Op, inputs: &[&GpuTensor]) -> Result<Vec<GpuTensor>> {
    let out_shapes = op.output_shapes(&shapes(inputs))?;
    let outputs = out_shapes
        .iter()
        .enumerate()
        .map(|(i, s)| ctx.empty(s, op.output_dtype(i)))
        .collect::<Result<Vec<_>>>()?;
    let out_refs: Vec<&GpuTensor> = outputs.iter().collect();
    let prepared = divide::prepare(ctx, op, inputs, &out_refs)?;
    ctx.run(&prepared.dispatches)?;
    Ok(outputs)
}

/// The most loop iterations a row kernel may make per invocation on llvmpipe (lavapipe), which
/// ends an invocation's loops after 65,535 iterations in all, silently (measured: a softmax
/// over rows of 32,771 values came out wrong, 32,768 right; the row kernels loop over a row
/// two or three times). Elsewhere rows of any length run.
const LLVMPIPE_ROW_STEPS: usize = 16384;

/// Refuses, on llvmpipe, a row kernel that would loop `steps` times over each row (the row's
/// length, or its vec4s): Softmax, LayerNorm, GroupNorm's statistics, LpNormalization,
/// ArgMax, TopK, CumSum. (Reduce runs in passes instead, `reduce::MAX_REDUCED_PER_PASS`.)
pub(crate) fn check_row_steps(ctx: &Context, op: &str, len: usize, steps: usize) -> Result<()> {
    if ctx.is_cpu() && steps > LLVMPIPE_ROW_STEPS {
        return Err(Error::invalid(
            op,
            format!(
                "rows of {len} values are too long for llvmpipe, which ends shader loops after \
                 65,535 iterations (at most {LLVMPIPE_ROW_STEPS} steps per row, here {steps})"
            ),
        ));
    }
    Ok(())
}

/// Checks the number of inputs an op was given.
pub fn expect_inputs(op: &str, inputs: usize, min: usize, max: usize) -> Result<()> {
    if inputs < min || inputs > max {
        let want = if min == max {
            format!("{min}")
        } else {
            format!("{min} to {max}")
        };
        return Err(Error::invalid(
            op,
            format!("expected {want} inputs, got {inputs}"),
        ));
    }
    Ok(())
}

/// `Op::output_shapes` of a one-input op whose shape rule `rule` says what is wrong as a message.
pub fn one_output(
    op: &str,
    inputs: &[&[usize]],
    rule: impl FnOnce(&[usize]) -> std::result::Result<Vec<usize>, String>,
) -> Result<Vec<Vec<usize>>> {
    expect_inputs(op, inputs.len(), 1, 1)?;
    let out = rule(inputs[0]).map_err(|m| Error::invalid(op, m))?;
    Ok(vec![out])
}

/// Checks that `prepare` was handed exactly one output of the shape the op's rule gives.
pub fn check_output(op: &str, outputs: &[&GpuTensor], expected: &[usize]) -> Result<()> {
    if outputs.len() != 1 || outputs[0].shape != expected {
        return Err(Error::shape(
            op,
            "y",
            format!("{expected:?}"),
            format!("{:?}", outputs.iter().map(|o| &o.shape).collect::<Vec<_>>()),
        ));
    }
    Ok(())
}

/// Rejects zero-sized dimensions, which no kernel dispatches for.
pub fn non_empty(op: &str, tensor: &str, shape: &[usize]) -> Result<()> {
    if shape.contains(&0) {
        return Err(Error::shape(
            op,
            tensor,
            "no zero-sized dimension",
            format!("{shape:?}"),
        ));
    }
    Ok(())
}

/// Rejects tensors the kernels cannot index with u32 (one invocation or element per index).
pub fn fits_u32(op: &str, tensor: &str, shape: &[usize]) -> Result<()> {
    if numel(shape) > u32::MAX as usize {
        return Err(Error::shape(
            op,
            tensor,
            "fewer than 2^32 elements",
            shape_str(shape),
        ));
    }
    Ok(())
}

/// Elements one invocation handles along the last axis in the flat elementwise kernels
/// (binary.wgsl, strided_copy.wgsl): the largest of 16, 8, 4, 2 dividing it, else 1, so the
/// per-axis index decode is paid once per run.
pub fn last_axis_run(shape: &[usize]) -> usize {
    let last = shape.last().copied().unwrap_or(1);
    [16, 8, 4, 2]
        .into_iter()
        .find(|r| last % r == 0)
        .unwrap_or(1)
}

/// Bytes of a `#[repr(C)]` parameter struct for the uniform at the end of a bind group.
pub fn params_bytes<T: bytemuck::Pod>(p: &T) -> Vec<u8> {
    bytemuck::bytes_of(p).to_vec()
}

/// Lists wgsl_struct! types as (name, WGSL declaration) parts and their layouts.
macro_rules! wgsl_structs {
    ($($t:ty),* $(,)?) => {
        fn struct_parts() -> Vec<(&'static str, String)> {
            vec![$((<$t as WgslStruct>::NAME, <$t as WgslStruct>::wgsl())),*]
        }
        /// (name, size, field offsets) of every part struct, for the layout test.
        #[cfg(test)]
        fn struct_layouts() -> Vec<(&'static str, usize, Vec<(&'static str, usize)>)> {
            vec![$((
                <$t as WgslStruct>::NAME,
                std::mem::size_of::<$t>(),
                <$t as WgslStruct>::offsets(),
            )),*]
        }
    };
}

wgsl_structs!(
    attention::CoreParams,
    attention::ProjParams,
    norm::BnParams,
    norm::NormParams,
    einsum::EinsumParams,
    elementwise::BinaryParams,
    elementwise::UnaryParams,
    fused_elementwise::FusedParams,
    layout::BlockParams,
    layout::CopyParams,
    layout::GatherParams,
    layout::Transpose4Params,
    concat::ConcatParams,
    conv::ConvParams,
    conv::PackParams,
    conv::Row8Params,
    conv_im2col::Im2colParams,
    conv_im2col::ConvRowsParams,
    conv_transpose::ShuffleParams,
    group_norm::GroupNormParams,
    matmul::MatmulParams,
    matmul::SgParams,
    matmul::UbParams,
    pool::PoolParams,
    reduce::ReduceParams,
    reduce::StatsParams,
    resize::ResizeParams,
    resize::Resize2dParams,
    resize::Double2xParams,
    select::WhereParams,
    softmax::RowParams,
    token_attention::TokenAttentionParams,
    warp::WarpParams,
    pad::PadParams,
    topk::TopKParams,
    trilu::TriluParams,
    one_hot::OneHotParams,
    scatter::ScatterParams,
);

/// The Rust-made WGSL parts a shader can `#include` by name: the uniform structs declared with
/// `wgsl_struct!`, and `Row8Uniform`, the uniform-weight conv kernels' block: the Row8Params
/// header, then `UNIFORM_WEIGHTS` weight vec4s (`wt[((cbl * ncin + ci) * KH + ky) * KW + kx]`
/// = the vec4 over output channels 4 (cb0 + cbl) .. + 3, zero beyond Cout).
pub(crate) fn wgsl_parts() -> Vec<(&'static str, String)> {
    let mut parts = struct_parts();
    parts.push((
        "MatmulUbUniform",
        format!(
            "struct MatmulUbUniform {{\n{}    wt: array<vec4<f32>, {}>,\n}}\n",
            <matmul::UbParams as WgslStruct>::members(),
            matmul::UB_WEIGHTS
        ),
    ));
    parts.push((
        "Row8Uniform",
        format!(
            "struct Row8Uniform {{\n{}    wt: array<vec4<f32>, {}>,\n}}\n",
            <conv::Row8Params as WgslStruct>::members(),
            conv::UNIFORM_WEIGHTS
        ),
    ));
    parts
}

/// `shader!("conv2d_direct")`: `shaders/conv2d_direct.wgsl` composed (includes resolved
/// against `ops::wgsl_parts` and `shaders/common/`), once per process.
#[macro_export]
macro_rules! shader {
    ($name:literal) => {
        $crate::gpu::Shader::composed(
            $name,
            || {
                include_str!(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/shaders/",
                    $name,
                    ".wgsl"
                ))
                .to_string()
            },
            $crate::ops::wgsl_parts,
        )
    };
}

/// Every hand-written shader, as `shader!` composes it (the shader tests check the list
/// against the files under `shaders/`).
fn hand_shaders() -> Vec<Shader> {
    vec![
        crate::shader!("argmax"),
        crate::shader!("attention"),
        crate::shader!("attention_proj"),
        crate::shader!("batchnorm"),
        crate::shader!("binary"),
        crate::shader!("block_copy"),
        crate::shader!("concat"),
        crate::shader!("concat_run"),
        crate::shader!("conv2d_direct"),
        crate::shader!("conv2d_grouped"),
        crate::shader!("conv2d_pack"),
        crate::shader!("conv2d_row8"),
        crate::shader!("conv2d_tiled"),
        crate::shader!("conv_rows_out"),
        crate::shader!("conv_transpose2d_direct"),
        crate::shader!("conv_transpose2d_k2s2"),
        crate::shader!("conv_transpose2d_s2"),
        crate::shader!("cumsum"),
        crate::shader!("einsum"),
        crate::shader!("gather"),
        crate::shader!("im2col"),
        crate::shader!("group_norm"),
        crate::shader!("group_norm_stats"),
        crate::shader!("layernorm"),
        crate::shader!("layernorm_v4"),
        crate::shader!("lp_norm"),
        crate::shader!("matmul"),
        crate::shader!("matmul_v4"),
        crate::shader!("one_hot"),
        crate::shader!("pad"),
        crate::shader!("pixel_shuffle2x2"),
        crate::shader!("pool"),
        crate::shader!("reduce"),
        crate::shader!("resize"),
        crate::shader!("resize2d"),
        crate::shader!("resize_nearest2x"),
        crate::shader!("resize_linear_up"),
        crate::shader!("row_stats"),
        crate::shader!("scatter"),
        crate::shader!("softmax"),
        crate::shader!("strided_copy"),
        crate::shader!("table_warp"),
        crate::shader!("token_attention"),
        crate::shader!("token_attention_v4"),
        crate::shader!("topk"),
        crate::shader!("transpose4"),
        crate::shader!("trilu"),
        crate::shader!("unary"),
        crate::shader!("warp"),
        crate::shader!("where"),
    ]
}

/// Every shader the ops can compile, composed: each of their files under `shaders/` and each
/// generated variant (the conv table, matmul_sg, token_attention_sg, a fused elementwise
/// program); `crate::all_shaders`
/// adds the layers above.
pub fn all_shaders() -> Vec<Shader> {
    let mut all = hand_shaders();
    all.extend(conv_gen::VARIANTS.iter().map(|v| v.shader()));
    all.extend(conv_gen::DW_VARIANTS.iter().map(|v| v.shader()));
    all.push(matmul_sg());
    all.push(matmul_sg4());
    all.push(matmul_sg2d());
    all.extend(matmul_gen::GEMV_ROWS.iter().map(|&r| matmul_gemv(r)));
    all.extend(matmul_gen::UB_VARIANTS.iter().map(|v| v.shader()));
    all.push(token_attention_sg());
    all.push(fused_elementwise::example_shader());
    all
}

/// The generated subgroup MatMul kernel, composed once.
pub(crate) fn matmul_sg() -> Shader {
    Shader::composed("matmul_sg", || matmul_gen::wgsl(2), wgsl_parts)
}

/// `matmul_sg` with 16 columns per subgroup lane group (4 vec4s per lane), composed once.
pub(crate) fn matmul_sg4() -> Shader {
    Shader::composed("matmul_sg4", || matmul_gen::wgsl(4), wgsl_parts)
}

/// The 2-D subgroup tile MatMul kernel (64 x 32 per subgroup), composed once.
pub(crate) fn matmul_sg2d() -> Shader {
    Shader::composed("matmul_sg2d", matmul_gen::wgsl_2d, wgsl_parts)
}

/// The few-row subgroup MatMul kernel of `r` rows per subgroup (K split over the lanes),
/// composed once per `r`.
pub(crate) fn matmul_gemv(r: usize) -> Shader {
    let name: &'static str = match r {
        1 => "matmul_gemv1",
        2 => "matmul_gemv2",
        _ => "matmul_gemv4",
    };
    Shader::composed(name, move || matmul_gen::wgsl_gemv(r), wgsl_parts)
}

/// The generated subgroup TokenAttention kernel, composed once.
pub(crate) fn token_attention_sg() -> Shader {
    Shader::composed("token_attention_sg", token_attention_gen::wgsl, wgsl_parts)
}

#[cfg(test)]
mod tests {
    /// Each part struct's WGSL layout (naga) is its Rust layout: size and every field offset.
    #[test]
    fn wgsl_structs_have_the_rust_layout() {
        for (name, size, offsets) in super::struct_layouts() {
            let src = super::struct_parts()
                .into_iter()
                .find(|(n, _)| *n == name)
                .map(|(_, s)| s)
                .unwrap();
            let module = naga::front::wgsl::parse_str(&src).unwrap();
            let mut layouter = naga::proc::Layouter::default();
            layouter.update(module.to_ctx()).unwrap();
            let (handle, ty) = module
                .types
                .iter()
                .find(|(_, t)| t.name.as_deref() == Some(name))
                .unwrap();
            let naga::TypeInner::Struct { members, span } = &ty.inner else {
                panic!("{name} is not a struct")
            };
            assert_eq!(layouter[handle].size as usize, size, "{name}: size");
            assert_eq!(*span as usize, size, "{name}: span");
            for (field, off) in offsets {
                if let Some(m) = members.iter().find(|m| m.name.as_deref() == Some(field)) {
                    assert_eq!(m.offset as usize, off, "{name}.{field}: offset");
                }
            }
        }
    }
}
