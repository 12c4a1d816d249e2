//! The graph IR, static shape inference, the rewrite passes and the compiled plan (executor).

pub mod ir;
pub mod lower;
pub mod passes;
pub mod plan;
pub mod rewrite;
pub mod shapes;

pub use ir::{DType, Data, Graph, HostTensor, Node, Op, Value, ValueId};
