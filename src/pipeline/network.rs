//! The BEV network stage: an ONNX model with the uNetXST interface run through
//! [`crate::session::Session`]. Inputs `front`, `rear`, `left`, `right` [1, C, h, w] (one-hot
//! camera classes) and `homographies` [4, 3, 3] (H_norm per camera at the network size, from
//! the rig); output `logits` [1, K, h, w]. The sizes are read from the model: the cameras may
//! come in at a whole multiple of the output grid (a model with a stride-2 stem takes 128x256
//! cameras for a 64x128 BEV grid); the homographies are those of the output grid.

use std::path::{Path, PathBuf};

use crate::bev::geometry::{rows, RigGeometry};
use crate::bev::rig::{Rig, STANDARD_CAMERAS};
use crate::session::Session;
use crate::tensor::Tensor;
use crate::{Error, Result};

pub const HOMOGRAPHIES: &str = "homographies";
pub const LOGITS: &str = "logits";

/// What a BEV network's camera inputs hold, and so what `--rgb` hands it from the segmenter:
/// the one-hot of the segmenter's argmax (class images; every network before session 10), or
/// the segmenter's class probabilities (softmax over its logits at the same camera pixels,
/// summed through the class map), which keep the car / truck / bus doubt the argmax drops.
/// Class images are certain, so without `--rgb` the input is their one-hot either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraInput {
    OneHot,
    Probabilities,
}

impl CameraInput {
    /// The key of a weights metadata file (`<model>.json` beside the ONNX file, written by
    /// training/export.py) that names the input kind.
    pub const KEY: &'static str = "camera_input";

    /// The metadata value (and `--camera-input` argument): `one_hot` or `probabilities`.
    pub fn name(self) -> &'static str {
        match self {
            CameraInput::OneHot => "one_hot",
            CameraInput::Probabilities => "probabilities",
        }
    }

    /// `one_hot` (or `one-hot`) or `probabilities`.
    pub fn parse(s: &str) -> Option<CameraInput> {
        match s {
            "one_hot" | "one-hot" => Some(CameraInput::OneHot),
            "probabilities" => Some(CameraInput::Probabilities),
            _ => None,
        }
    }

    /// `parse`, with an error for a command line (`--camera-input`).
    pub fn from_arg(s: &str) -> std::result::Result<CameraInput, String> {
        Self::parse(s).ok_or_else(|| format!("expected one_hot or probabilities, got `{s}`"))
    }

    /// The metadata file of `model`: the same path with the extension `.json`.
    pub fn metadata_path(model: &Path) -> PathBuf {
        model.with_extension("json")
    }

    /// The input kind `model`'s metadata file names: one-hot when there is no such file or it
    /// has no [`KEY`](Self::KEY) (the files written before the key existed). A file that is
    /// not a JSON object, or a value other than the two kinds, is an error naming file and key.
    pub fn of_model(model: &Path) -> Result<CameraInput> {
        let file = Self::metadata_path(model);
        let text = match std::fs::read_to_string(&file) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(CameraInput::OneHot),
            Err(e) => return Err(Error::io(&file, e)),
        };
        let bad = |msg: String| Error::Config {
            file: file.clone(),
            key: Self::KEY.into(),
            msg,
        };
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            bad(format!(
                "the model's metadata file is not JSON ({e}); fix it, or pass --camera-input"
            ))
        })?;
        let Some(obj) = v.as_object() else {
            return Err(bad("the model's metadata file is not a JSON object".into()));
        };
        match obj.get(Self::KEY) {
            None => Ok(CameraInput::OneHot),
            Some(val) => val.as_str().and_then(Self::parse).ok_or_else(|| {
                bad(format!(
                    "expected \"one_hot\" or \"probabilities\", got {val}"
                ))
            }),
        }
    }
}

pub struct BevNetwork {
    pub file: PathBuf,
    /// Network (output) grid (h, w): the BEV map and its homographies.
    pub size: (usize, usize),
    /// Camera input size (h, w): `size` times a whole factor (1 for the first models).
    pub input_size: (usize, usize),
    /// One-hot classes per camera input (C).
    pub in_classes: usize,
    /// Output classes (K).
    pub out_classes: usize,
    /// H_norm of the four cameras, row-major, front/rear/left/right.
    pub homographies: Vec<f32>,
    session: Session,
    /// Session input index of each camera (front, rear, left, right) and of `homographies`.
    camera_inputs: [usize; 4],
    homography_input: usize,
    logits_output: usize,
    out: Tensor,
}

/// The whole factor f with `camera` = f x `grid` on both axes (1 when they are equal): the
/// cameras of a BEV network may come in at a multiple of its output grid.
pub fn grid_factor(camera: (usize, usize), grid: (usize, usize)) -> Option<usize> {
    let ((h, w), (oh, ow)) = (camera, grid);
    (oh > 0 && ow > 0 && h % oh == 0 && w % ow == 0 && h / oh == w / ow).then(|| h / oh)
}

fn shape_str(s: &[usize]) -> String {
    format!("{s:?}")
}

impl BevNetwork {
    /// Loads and compiles the model and checks its interface; the camera size comes from the
    /// camera inputs' shape, the grid from `logits`, the homographies from the rig at the grid.
    pub fn load(file: &Path, rig: &Rig) -> Result<BevNetwork> {
        Self::load_with(file, rig, None)
    }

    /// `load`, telling `progress` the load's stages (see `SessionOptions::progress`).
    pub fn load_with(
        file: &Path,
        rig: &Rig,
        progress: Option<crate::session::LoadProgress>,
    ) -> Result<BevNetwork> {
        let opts = crate::session::SessionOptions {
            progress,
            ..Default::default()
        };
        Self::load_opts(file, rig, &opts)
    }

    /// Another stream of the same network for frames in flight: its own GPU context (its own
    /// queue, so its submits run beside the first stream's) and the kernels the first load
    /// chose (`autotune_cached_only`), so both give the same bits for a frame.
    pub fn another_stream(&self, rig: &Rig) -> Result<BevNetwork> {
        let opts = crate::session::SessionOptions {
            context: Some(std::sync::Arc::new(crate::gpu::Context::new()?)),
            autotune_cached_only: true,
            ..Default::default()
        };
        Self::load_opts(&self.file, rig, &opts)
    }

    fn load_opts(
        file: &Path,
        rig: &Rig,
        opts: &crate::session::SessionOptions,
    ) -> Result<BevNetwork> {
        if !file.is_file() {
            return Err(Error::data(
                file,
                "model file not found (the shipped network is weights/bev_unetxst.onnx; pass --model FILE, or --ipm for the baseline only)",
            ));
        }
        let session = Session::load_with(file, opts)?;
        let bad =
            |what: &str, msg: String| Error::invalid(format!("{}: {what}", file.display()), msg);
        let find = |name: &str| session.inputs().iter().position(|i| i.name == name);
        let names: Vec<String> = session
            .inputs()
            .iter()
            .map(|i| format!("{} {}", i.name, shape_str(&i.shape)))
            .collect();
        let mut camera_inputs = [0usize; 4];
        let mut dims: Option<[usize; 4]> = None;
        for (k, cam) in STANDARD_CAMERAS.iter().enumerate() {
            let i = find(cam).ok_or_else(|| {
                bad(&format!("input `{cam}`"), format!("missing; a BEV network takes front, rear, left, right and homographies (this model: {})", names.join(", ")))
            })?;
            let shape = &session.inputs()[i].shape;
            let d = match shape.as_slice() {
                [1, c, h, w] if *c > 0 && *h > 0 && *w > 0 => [1, *c, *h, *w],
                _ => {
                    return Err(bad(
                        &format!("input `{cam}`"),
                        format!("expected [1, C, h, w], got {}", shape_str(shape)),
                    ))
                }
            };
            if let Some(prev) = dims {
                if prev != d {
                    return Err(bad(
                        &format!("input `{cam}`"),
                        format!(
                            "shape {} differs from `front` {}",
                            shape_str(&d),
                            shape_str(&prev)
                        ),
                    ));
                }
            }
            dims = Some(d);
            camera_inputs[k] = i;
        }
        let [_, c, h, w] = dims.unwrap_or([1, 0, 0, 0]);
        let homography_input = find(HOMOGRAPHIES).ok_or_else(|| {
            bad(
                "input `homographies`",
                format!("missing (this model: {})", names.join(", ")),
            )
        })?;
        let hs = &session.inputs()[homography_input].shape;
        if hs.as_slice() != [4, 3, 3] {
            return Err(bad(
                "input `homographies`",
                format!("expected [4, 3, 3], got {}", shape_str(hs)),
            ));
        }
        if session.inputs().len() != 5 {
            return Err(bad(
                "inputs",
                format!(
                    "expected exactly front, rear, left, right, homographies; got {}",
                    names.join(", ")
                ),
            ));
        }
        let logits_output = match session.outputs().iter().position(|o| o.name == LOGITS) {
            Some(k) => k,
            None if session.outputs().len() == 1 => 0,
            None => return Err(bad("output `logits`", "missing".into())),
        };
        let os = &session.outputs()[logits_output].shape;
        let (k, oh, ow) = match os.as_slice() {
            [1, k, oh, ow] if *k > 0 && grid_factor((h, w), (*oh, *ow)).is_some() => {
                (*k, *oh, *ow)
            }
            _ => {
                return Err(bad(
                    "output `logits`",
                    format!(
                        "expected [1, K, {h}/f, {w}/f] for a whole factor f (the camera inputs are {h}x{w}), got {}",
                        shape_str(os)
                    ),
                ))
            }
        };
        let homographies = Self::rig_homographies(rig, (oh, ow))?;
        Ok(BevNetwork {
            file: file.to_path_buf(),
            size: (oh, ow),
            input_size: (h, w),
            in_classes: c,
            out_classes: k,
            homographies,
            session,
            camera_inputs,
            homography_input,
            logits_output,
            out: Tensor {
                shape: vec![],
                data: vec![],
            },
        })
    }

    /// The session (for reports: dispatch count, memory, ops).
    pub fn session(&self) -> &Session {
        &self.session
    }
    /// H_norm of the standard cameras at `size`, as the model's `homographies` input.
    pub fn rig_homographies(rig: &Rig, size: (usize, usize)) -> Result<Vec<f32>> {
        let geo = RigGeometry::new(rig, Some(size))?;
        let mut out = Vec::with_capacity(36);
        for name in STANDARD_CAMERAS {
            let i = rig
                .cameras
                .iter()
                .position(|c| c.name == name)
                .ok_or_else(|| Error::Config {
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

    /// One frame: `one_hot` = the four camera planes [4][C][H][W] (`input_size`) in network
    /// input order; `logits` receives [K][h][w] (`size`).
    pub fn run(&mut self, one_hot: &[f32], logits: &mut Vec<f32>) -> Result<()> {
        let (ih, iw) = self.input_size;
        let plane = self.in_classes * ih * iw;
        if one_hot.len() != 4 * plane {
            return Err(Error::shape(
                "BEV network",
                "camera one-hot",
                format!("4 x {plane} values"),
                format!("{}", one_hot.len()),
            ));
        }
        // The repeated-run path: straight into the plan's input buffers, no Tensor copies
        // (shapes were checked at load).
        let (plan, ctx) = (self.session.current_plan()?, self.session.context());
        for (k, &i) in self.camera_inputs.iter().enumerate() {
            plan.write_input(ctx, i, &one_hot[k * plane..(k + 1) * plane])?;
        }
        plan.write_input(ctx, self.homography_input, &self.homographies)?;
        self.session.execute()?;
        std::mem::swap(&mut self.out.data, logits);
        let r = self
            .session
            .read_output_into(self.logits_output, &mut self.out);
        std::mem::swap(&mut self.out.data, logits);
        r?;
        let (h, w) = self.size;
        if logits.len() != self.out_classes * h * w {
            return Err(Error::shape(
                "BEV network",
                LOGITS,
                format!("{} values", self.out_classes * h * w),
                format!("{}", logits.len()),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::grid_factor;

    #[test]
    fn grid_factor_is_whole_and_the_same_on_both_axes() {
        assert_eq!(grid_factor((64, 128), (64, 128)), Some(1));
        assert_eq!(grid_factor((128, 256), (64, 128)), Some(2));
        assert_eq!(grid_factor((128, 256), (64, 64)), None); // 2 vs 4
        assert_eq!(grid_factor((100, 200), (64, 128)), None); // not whole
        assert_eq!(grid_factor((64, 128), (0, 128)), None);
    }
}
