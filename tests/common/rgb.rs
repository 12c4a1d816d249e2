//! RGB test splits and the segmenter's pixel scores, shared by tests/run_bev_rgb.rs and
//! tests/evaluate.rs.

use std::path::{Path, PathBuf};

use bevrt::bev::imageio::read_rgb8;
use bevrt::bev::palette::Palette;
use bevrt::pipeline::segmenter::{SegScratch, Segmenter};

/// A 2-frame RGB test split; returns the split folder (front/, front-rgb/, ...).
pub fn rgb_set(root: &Path) -> PathBuf {
    super::generated_split(root, 2, 77, true)
}

/// Pixel accuracy and mIoU (%, classes present in either) of the segmenter on every camera
/// image of `set` against its class images (colours outside the palette ignored).
pub fn segmenter_scores(seg: &Segmenter, set: &Path, palette: &Palette) -> (f64, f64, usize) {
    let n = palette.num_classes();
    let mut conf = vec![0u64; n * n];
    let mut scratch = SegScratch::default();
    let (mut out, mut truth) = (Vec::new(), Vec::new());
    let mut images = 0;
    for cam in ["front", "rear", "left", "right"] {
        let mut names: Vec<PathBuf> = std::fs::read_dir(set.join(format!("{cam}-rgb")))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        for p in names {
            let rgb = read_rgb8(&p).unwrap();
            let cls = read_rgb8(&set.join(cam).join(p.file_name().unwrap())).unwrap();
            assert_eq!((rgb.width, rgb.height), (cls.width, cls.height));
            seg.segment(&rgb, &mut scratch, &mut out).unwrap();
            // Deterministic: a second run gives the same classes.
            let first = out.clone();
            seg.segment(&rgb, &mut scratch, &mut out).unwrap();
            assert_eq!(
                first,
                out,
                "{}: segmentation not deterministic",
                p.display()
            );
            palette.encode_classes(&cls.data, &mut truth).unwrap();
            assert_eq!(out.len(), truth.len());
            for (&o, &t) in out.iter().zip(&truth) {
                if (t as usize) < n {
                    conf[t as usize * n + o as usize] += 1;
                }
            }
            images += 1;
        }
    }
    let total: u64 = conf.iter().sum();
    let correct: u64 = (0..n).map(|c| conf[c * n + c]).sum();
    let mut ious = Vec::new();
    for c in 0..n {
        let tp = conf[c * n + c];
        let row: u64 = (0..n).map(|k| conf[c * n + k]).sum();
        let col: u64 = (0..n).map(|k| conf[k * n + c]).sum();
        let union = row + col - tp;
        if union > 0 {
            ious.push(tp as f64 / union as f64);
        }
    }
    let miou = 100.0 * ious.iter().sum::<f64>() / ious.len().max(1) as f64;
    (100.0 * correct as f64 / total.max(1) as f64, miou, images)
}
