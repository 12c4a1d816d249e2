//! bevrt: a WGSL/wgpu inference runtime for multi-camera semantic bird's-eye-view networks.
//!
//! Layers, each using only those below it (see docs/architecture.md):
//! `pipeline` -> `synth` / `bev` / `session` -> `graph` / `onnx` -> `ops` -> `tensor` -> `gpu` -> `error`.

pub mod bench;
pub mod bev;
pub mod error;
pub mod gpu;
pub mod graph;
pub mod onnx;
pub mod ops;
pub mod pipeline;
pub mod session;
pub mod synth;
pub mod tensor;

pub use error::{Error, Result};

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
