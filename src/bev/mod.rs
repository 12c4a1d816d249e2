//! Camera rigs, BEV geometry (homographies), palettes, the classic IPM baseline, metrics
//! and Cam2BEV-layout set discovery. See docs/geometry.md.

pub mod carla;
pub mod frames;
pub mod geometry;
pub mod imageio;
pub mod ipm;
pub mod ipm_gpu;
pub mod metrics;
pub mod palette;
pub mod rig;

pub use frames::{discover, Frame, FrameSet};
pub use geometry::{
    bev_to_camera_normalized, crop_resize_nearest, image_to_bev, in_half_space, BevGrid,
    CameraModel, CropResize, RigGeometry,
};
pub use metrics::ConfusionMatrix;
pub use palette::Palette;
pub use rig::{CameraParams, Rig};
