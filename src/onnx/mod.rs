//! ONNX: the protobuf messages (`proto`) and the importer to the graph IR (`import`).
//! Knows nothing of the GPU.

pub mod import;
pub mod npy;
pub mod proto;

pub use import::{import_bytes, load, ImportOptions, Model};
