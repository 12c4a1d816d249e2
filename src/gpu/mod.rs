//! Everything wgpu, in one place: the context (adapter, device, limits, features), the
//! pipeline cache, prepared dispatches, the buffer pool, the GPU-time profiler and the
//! kernel-variant autotune cache.

pub mod autotune;
pub mod context;
pub mod dispatch;
pub mod pipelines;
pub mod pool;
pub mod profiler;
pub mod wgsl;

pub use context::Context;
pub use dispatch::{grid, Dispatch};
pub use pipelines::Pipeline;
pub use profiler::Profiler;
pub use wgsl::Shader;
