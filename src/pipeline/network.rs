//! The BEV network stage: an ONNX model with the uNetXST interface run through
//! [`crate::session::Session`]. Inputs `front`, `rear`, `left`, `right` [1, C, h, w] (one-hot
//! camera classes) and `homographies` [4, 3, 3] (H_norm per camera at the network size, from
//! the rig); output `logits` [1, K, h, w]. The network size is read from the model.

use std::path::{Path, PathBuf};

use crate::bev::geometry::{rows, RigGeometry};
use crate::bev::rig::{Rig, STANDARD_CAMERAS};
use crate::{Error, Result};

pub const HOMOGRAPHIES: &str = "homographies";
pub const LOGITS: &str = "logits";

pub struct BevNetwork {
    pub file: PathBuf,
    /// Network size (h, w).
    pub size: (usize, usize),
    /// One-hot classes per camera input (C).
    pub in_classes: usize,
    /// Output classes (K).
    pub out_classes: usize,
    /// H_norm of the four cameras, row-major, front/rear/left/right.
    pub homographies: Vec<f32>,
}

impl BevNetwork {
    pub fn load(file: &Path, rig: &Rig) -> Result<BevNetwork> {
        let _ = (file, rig, STANDARD_CAMERAS, HOMOGRAPHIES, LOGITS);
        Err(Error::invalid("session", "not available yet"))
    }

    /// H_norm of the standard cameras at `size`, as the model's `homographies` input.
    pub fn rig_homographies(rig: &Rig, size: (usize, usize)) -> Result<Vec<f32>> {
        let geo = RigGeometry::new(rig, Some(size))?;
        let mut out = Vec::with_capacity(36);
        for name in STANDARD_CAMERAS {
            let i = rig.cameras.iter().position(|c| c.name == name).ok_or_else(|| Error::Config {
                file: rig.dir.clone(),
                key: name.into(),
                msg: "the network needs this camera in the rig".into(),
            })?;
            for r in rows(&geo.bev_to_camera_normalized[i]) {
                out.extend(r.iter().map(|&v| v as f32));
            }
        }
        Ok(out)
    }

    /// One frame: `one_hot` = the four camera planes [4][C][h][w] in network input order;
    /// `logits` receives [K][h][w].
    pub fn run(&mut self, one_hot: &[f32], logits: &mut [f32]) -> Result<()> {
        let _ = (one_hot, logits);
        Err(Error::invalid("session", "not available yet"))
    }
}
