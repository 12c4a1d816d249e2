//! The runtime's machinery, for the project's tests, benchmarks and tools: the graph IR,
//! rewriter and passes (`graph`), the ops with their graph nodes, kernels and CPU twins (`ops`),
//! and the GPU context, pipelines, pools and autotune (`gpu`); the fuzz targets' entry points
//! (`fuzzing`). No stability promise: a linking
//! user needs `Session`, `Tensor` and the BEV parts at the crate root. The folders stay
//! src/gpu, src/graph and src/ops; inside the crate they are also `crate::gpu` and so on.

#[path = "fuzzing.rs"]
pub mod fuzzing;
#[path = "gpu/mod.rs"]
pub mod gpu;
#[path = "graph/mod.rs"]
pub mod graph;
#[path = "ops/mod.rs"]
pub mod ops;
