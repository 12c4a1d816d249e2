//! Procedural dataset generator: random street scenes seen by a rig's cameras, with the
//! semantic BEV label and its occlusion, in the Cam2BEV layout (docs/dataset.md).
//!
//! - [`scene`]: the scene model (ground layout + boxes) and its random generator.
//! - [`render`]: ray casting a scene into camera images and the BEV label.
//! - [`dataset`]: splits, file names and writing a whole dataset.
//! - [`classes`]: the classes and their exact palette colours.
//! - [`photo`]: photo-like shading of the camera rays (`--rgb`).

pub mod classes;
pub mod dataset;
pub mod photo;
pub mod render;
pub mod scene;

pub use classes::{Class, NUM_CLASSES};
pub use dataset::{write_dataset, DatasetOptions, DatasetSummary};
pub use photo::Lighting;
pub use render::{FrameImages, Renderer};
pub use scene::{Ground, Object, Piece, Rect, Road, Scene, Side};

use crate::bev::rig::Rig;
use crate::Result;

/// Frame `index` of the dataset with seed `seed`, rendered for `rig`. Builds a renderer
/// per call: for many frames, build one [`Renderer`] and call
/// `renderer.render(&Scene::random(seed, index))`.
pub fn generate_frame(rig: &Rig, seed: u64, index: u64) -> Result<FrameImages> {
    let renderer = Renderer::new(rig)?;
    Ok(renderer.render(&Scene::random(seed, index)))
}
