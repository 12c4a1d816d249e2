//! bevrt: a WGSL/wgpu inference runtime for multi-camera semantic bird's-eye-view networks.
//!
//! Layers, each using only those below it (see docs/architecture.md):
//! `pipeline` -> `synth` / `bev` / `session` -> `graph` / `onnx` -> `ops` -> `tensor` -> `gpu` -> `error`.
//!
//! The public API is what a linking user needs: [`session::Session`] (load an ONNX model, run
//! it by input and output names), [`tensor::Tensor`] / [`tensor::HostTensor`], [`Error`], the
//! BEV parts ([`bev`]: rigs, geometry, palettes, IPM, metrics, frame sets), the BEV job
//! ([`pipeline`]), the synthetic dataset ([`synth`]), ONNX import options and `.npy` files
//! ([`onnx`]) and the frame-timing loop ([`bench`]). The runtime's machinery (graph IR and
//! passes, ops and kernels, the GPU context) sits under [`internals`]: public for the project's
//! tests, benchmarks and tools, with no stability promise.

pub mod bench;
pub mod bev;
pub mod error;
pub mod onnx;
pub mod pipeline;
pub mod session;
pub mod synth;
pub mod tensor;

pub mod internals;

pub(crate) use internals::{gpu, graph, ops};

pub use error::{Error, Result};
pub use session::{Session, SessionOptions};
pub use tensor::{DType, HostTensor, Tensor};

/// Every shader the runtime can compile, composed (includes resolved, generated variants
/// from their tables): what tests/shaders.rs validates with naga.
pub fn all_shaders() -> Vec<gpu::Shader> {
    let mut all = ops::all_shaders();
    all.push(bev::ipm_gpu::composite_shader());
    all
}

/// The README's library example, compiled as a doc test so it cannot rot.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
