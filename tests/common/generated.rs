//! Parity fixtures whose weights are regenerated, not committed (tests/segformer.rs,
//! tests/onnx_zoo_models.rs; written by training/onnx_fixture_common.py `write_fixture`): a
//! folder with model.onnx (large initializers as external data in `weights.bin`), weights.json
//! (per tensor its SplitMix64 seed, scale and offset; the input's seed) and output.npy
//! (onnxruntime's output on those weights and that input).

use std::path::{Path, PathBuf};

use bevrt::onnx::npy;
use bevrt::tensor::Tensor;
use serde::Deserialize;

use super::Rng;

#[derive(Deserialize)]
pub struct Spec {
    pub input: Generated,
    pub output: Named,
    pub weights_file: String,
    pub weights_bytes: usize,
    pub tensors: Vec<WeightSpec>,
}

#[derive(Deserialize)]
pub struct Generated {
    pub name: String,
    pub shape: Vec<usize>,
    pub seed: u64,
    pub scale: f32,
    pub offset_value: f32,
}

#[derive(Deserialize)]
pub struct Named {
    pub name: String,
    pub shape: Vec<usize>,
}

#[derive(Deserialize)]
pub struct WeightSpec {
    pub name: String,
    pub offset: usize,
    pub count: usize,
    pub seed: u64,
    pub scale: f32,
    pub offset_value: f32,
    pub head: Vec<f32>,
}

/// offset + scale * u, u uniform in [-1, 1): the same f32 arithmetic as the Python script.
pub fn generate(seed: u64, count: usize, scale: f32, offset: f32) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..count).map(|_| offset + scale * rng.uniform()).collect()
}

/// A temp folder removed on drop (also when the test panics).
pub struct TempDir(pub PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// One fixture with its weights.bin regenerated into a temp folder beside a copy of model.onnx
/// (which also exercises the importer's external-data path).
pub struct Fixture {
    pub case: String,
    pub src: PathBuf,
    pub spec: Spec,
    pub dir: TempDir,
}

impl Fixture {
    /// `src`: the fixture folder; `case`: its name in messages; `script`: what writes it.
    pub fn regenerate(src: &Path, case: &str, script: &str) -> Fixture {
        let text = std::fs::read_to_string(src.join("weights.json"))
            .unwrap_or_else(|e| panic!("{case}: weights.json: {e} (run {script})"));
        let spec: Spec =
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{case}: weights.json: {e}"));
        // Check each tensor's first values so a generator mismatch is not mistaken for a
        // runtime bug.
        let mut bytes = vec![0u8; spec.weights_bytes];
        for t in &spec.tensors {
            let v = generate(t.seed, t.count, t.scale, t.offset_value);
            assert_eq!(
                &v[..t.head.len()],
                &t.head[..],
                "{case}: generated values of `{}` differ from the Python generator's",
                t.name
            );
            let dst = bytes
                .get_mut(t.offset..t.offset + 4 * t.count)
                .unwrap_or_else(|| panic!("{case}: tensor `{}` lies outside weights.bin", t.name));
            for (d, x) in dst.chunks_exact_mut(4).zip(&v) {
                d.copy_from_slice(&x.to_le_bytes());
            }
        }
        let dir = TempDir(
            std::env::temp_dir().join(format!("bevrt_fixture_{case}_{}", std::process::id())),
        );
        std::fs::create_dir_all(&dir.0).expect("temp dir");
        std::fs::copy(src.join("model.onnx"), dir.0.join("model.onnx")).expect("copy model.onnx");
        std::fs::write(dir.0.join(&spec.weights_file), &bytes).expect("write weights.bin");
        Fixture {
            case: case.to_string(),
            src: src.to_path_buf(),
            spec,
            dir,
        }
    }

    /// The copy of model.onnx beside the regenerated weights.
    pub fn model(&self) -> PathBuf {
        self.dir.0.join("model.onnx")
    }

    /// The generated input.
    pub fn input(&self) -> Tensor {
        let g = &self.spec.input;
        let n: usize = g.shape.iter().product();
        Tensor::new(
            g.shape.clone(),
            generate(g.seed, n, g.scale, g.offset_value),
        )
        .expect("input tensor")
    }

    /// onnxruntime's output (output.npy), checked against the shape in weights.json.
    pub fn reference(&self) -> Tensor {
        let case = &self.case;
        let want = npy::read(&self.src.join("output.npy"), false)
            .unwrap_or_else(|e| panic!("{case}: output.npy: {e}"));
        assert_eq!(
            want.shape, self.spec.output.shape,
            "{case}: output.npy shape vs weights.json"
        );
        want.to_tensor()
    }
}
