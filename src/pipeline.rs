//! The BEV pipeline above `bev` and `session`: a Cam2BEV-layout set of segmented camera
//! frames -> PNG decode -> palette one-hot on the network grid -> network run -> argmax ->
//! BEV palette PNGs and panels, with the IPM baseline and scores beside it; decode and encode
//! run on worker threads that overlap the network (see [`run`](mod@run)).
//!
//! `examples/run_bev` and `examples/evaluate` are thin command lines over [`run::run`] and
//! [`evaluate::evaluate`]. With `--rgb` ([`run::RgbOptions`]) the decode stage first turns
//! each RGB camera frame into a class image with a [`segmenter::Segmenter`]; everything after
//! it is unchanged.

pub(crate) mod decode;
mod encode;
pub mod evaluate;
mod font;
pub mod merge;
pub mod network;
pub mod outdir;
pub mod panel;
pub mod records;
pub mod report;
pub mod run;
pub mod scores;
pub mod segmenter;
pub mod shard;
mod validate;
mod workers;

pub use evaluate::{evaluate, EvalOptions, EvalReport};
pub use network::{BevNetwork, CameraInput};
pub use outdir::OutputDir;
pub use report::{FrameError, FrameErrorKind, PaletteSummary, Stage};
pub use run::{
    choose_model, default_input, default_model, default_rgb_model, run, Log, OutputOptions,
    RunOptions, RunReport,
};
pub use scores::Scores;
pub use segmenter::{ClassMap, Segmenter};
pub use shard::Shard;
