//! Segmentation metrics from one confusion matrix summed over a whole split:
//! IoU_c = TP / (TP + FP + FN) in percent, mIoU = mean of the per-class IoUs.
//!
//! A class absent from both the predictions and the labels of the whole split has no IoU
//! (0/0): it is reported as NaN (`null` in JSON) and left out of the mean, which is then
//! over the classes that occur. Label cells equal to [`super::palette::UNKNOWN`] are not
//! scored (counted in `ignored`).

use crate::{Error, Result};

#[derive(Debug, Clone, PartialEq)]
pub struct ConfusionMatrix {
    pub n: usize,
    /// counts[label * n + pred].
    pub counts: Vec<u64>,
    /// Label cells that were skipped (unknown label).
    pub ignored: u64,
}

impl ConfusionMatrix {
    pub fn new(n: usize) -> ConfusionMatrix {
        ConfusionMatrix {
            n,
            counts: vec![0; n * n],
            ignored: 0,
        }
    }

    /// Adds one map pair. Error when the lengths differ or a prediction is out of range;
    /// a label out of range is an error too except UNKNOWN (255), which is skipped.
    pub fn add(&mut self, pred: &[u8], label: &[u8]) -> Result<()> {
        if pred.len() != label.len() {
            return Err(Error::shape(
                "confusion matrix",
                "prediction",
                format!("{} cells (as the label)", label.len()),
                format!("{} cells", pred.len()),
            ));
        }
        let n = self.n;
        for (&p, &l) in pred.iter().zip(label) {
            if l == super::palette::UNKNOWN {
                self.ignored += 1;
                continue;
            }
            if p as usize >= n || l as usize >= n {
                return Err(Error::invalid(
                    "confusion matrix",
                    format!("class index out of range 0..{n}: prediction {p}, label {l}"),
                ));
            }
            self.counts[l as usize * n + p as usize] += 1;
        }
        Ok(())
    }

    /// Adds another matrix of the same size.
    pub fn merge(&mut self, other: &ConfusionMatrix) -> Result<()> {
        if other.n != self.n {
            return Err(Error::invalid(
                "confusion matrix",
                format!("cannot merge {} classes into {}", other.n, self.n),
            ));
        }
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
        self.ignored += other.ignored;
        Ok(())
    }

    pub fn get(&self, label: usize, pred: usize) -> u64 {
        self.counts[label * self.n + pred]
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// (TP, FP, FN) of one class.
    pub fn tp_fp_fn(&self, c: usize) -> (u64, u64, u64) {
        let tp = self.get(c, c);
        let pred_c: u64 = (0..self.n).map(|l| self.get(l, c)).sum();
        let label_c: u64 = (0..self.n).map(|p| self.get(c, p)).sum();
        (tp, pred_c - tp, label_c - tp)
    }

    /// Per-class IoU in percent; NaN for a class absent from predictions and labels.
    pub fn iou(&self) -> Vec<f64> {
        (0..self.n)
            .map(|c| {
                let (tp, fp, fneg) = self.tp_fp_fn(c);
                let d = tp + fp + fneg;
                if d == 0 {
                    f64::NAN
                } else {
                    100.0 * tp as f64 / d as f64
                }
            })
            .collect()
    }

    /// Mean of the defined per-class IoUs (percent); NaN when nothing was scored.
    pub fn miou(&self) -> f64 {
        let v: Vec<f64> = self.iou().into_iter().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }

    /// Share of scored cells predicted correctly, percent.
    pub fn pixel_accuracy(&self) -> f64 {
        let t = self.total();
        if t == 0 {
            return f64::NAN;
        }
        100.0 * (0..self.n).map(|c| self.get(c, c)).sum::<u64>() as f64 / t as f64
    }
}
