//! Camera rigs, BEV geometry (homographies), palettes, the classic IPM baseline, metrics
//! and Cam2BEV-layout set discovery. See docs/geometry.md.

pub mod geometry;
pub mod rig;

pub use geometry::{
    bev_to_camera_normalized, image_to_bev, in_half_space, BevGrid, CameraModel, CropResize,
};
pub use rig::{CameraParams, Rig};
