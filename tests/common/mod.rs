//! Shared test helpers: deterministic random tensors, tolerance checks, the shared GPU context.
#![allow(dead_code)]

pub mod generated;
pub mod rgb;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use bevrt::bev::Rig;
use bevrt::internals::gpu::Context;
use bevrt::synth::{write_dataset, DatasetOptions, Renderer};
use bevrt::tensor::Tensor;

pub fn ctx() -> Arc<Context> {
    match Context::shared() {
        Ok(c) => c,
        Err(e) => panic!(
            "tests need a GPU adapter (on Linux: apt-get install -y mesa-vulkan-drivers): {e}"
        ),
    }
}

/// A generated labelled test split of `frames` frames on the shipped rig (with photos in
/// `<camera>-rgb/` when `rgb`), written below `root`; returns the split folder.
pub fn generated_split(root: &Path, frames: u64, seed: u64, rgb: bool) -> PathBuf {
    let renderer = Renderer::new(&Rig::load(&Rig::default_dir()).unwrap()).unwrap();
    let opts = DatasetOptions {
        out: root.join("set"),
        frames,
        seed,
        split: [0.0, 0.0, 1.0],
        force: false,
        rgb,
    };
    write_dataset(&renderer, &opts, || {}).unwrap();
    root.join("set").join("test")
}

/// SplitMix64: a tiny, fixed PRNG so fixtures never change with a crate version.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    pub fn uniform(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn tensor(&mut self, shape: &[usize]) -> Tensor {
        let n: usize = shape.iter().product();
        Tensor::new(shape.to_vec(), (0..n).map(|_| self.uniform()).collect()).unwrap()
    }
}

/// max |got - want| <= tol * max(|want|, tiny), with a message naming the case.
pub fn assert_close(case: &str, got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{case}: length");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
    let mut worst = (0usize, 0f32);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let d = (g - w).abs();
        if !(d <= worst.1) {
            worst = (i, d);
        }
    }
    assert!(
        worst.1 <= tol * scale,
        "{case}: max error {} at {} (got {}, want {}), limit {} (tol {tol} x max|ref| {scale})",
        worst.1,
        worst.0,
        got[worst.0],
        want[worst.0],
        tol * scale
    );
}
