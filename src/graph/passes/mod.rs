//! Graph rewrites, each a small pass over the IR: shape inference with constant folding,
//! dead-node removal, fusions, and the memory plan (liveness-based buffer reuse).

pub mod canonicalize;
pub mod dce;
pub mod fold;
pub mod fuse;
pub mod fuse_elementwise;
pub mod memory;
