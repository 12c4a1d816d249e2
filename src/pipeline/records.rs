//! Per-frame records of a scale-out run (`--shard` / `--resume`, docs/scale_out.md):
//! `OUT/frames/<frame>.json`, written atomically after the frame's PNGs, holds the frame's
//! confusion matrices; it marks the frame complete and lets a resumed run add the scores of
//! the frames it does not redo, so its metrics are exact.

use std::path::Path;

use serde_json::Value;

use super::scores::json_str;
use crate::bev::imageio::read_rgb8;
use crate::bev::metrics::ConfusionMatrix;

/// The folder of the per-frame records in an output folder.
pub const RECORDS_DIR: &str = "frames";

/// `{"counts": [[row of label 0: predictions 0..n], ...], "ignored": k}`.
pub fn matrix_json(cm: &ConfusionMatrix) -> String {
    let rows: Vec<String> = cm
        .counts
        .chunks(cm.n.max(1))
        .map(|r| {
            let v: Vec<String> = r.iter().map(u64::to_string).collect();
            format!("[{}]", v.join(", "))
        })
        .collect();
    format!(
        "{{\"counts\": [{}], \"ignored\": {}}}",
        rows.join(", "),
        cm.ignored
    )
}

/// The inverse of [`matrix_json`]; None unless it is an `n` x `n` matrix.
pub fn parse_matrix(v: &Value, n: usize) -> Option<ConfusionMatrix> {
    let rows = v.get("counts")?.as_array()?;
    if rows.len() != n {
        return None;
    }
    let mut cm = ConfusionMatrix::new(n);
    for (l, row) in rows.iter().enumerate() {
        let row = row.as_array()?;
        if row.len() != n {
            return None;
        }
        for (p, x) in row.iter().enumerate() {
            cm.counts[l * n + p] = x.as_u64()?;
        }
    }
    cm.ignored = v.get("ignored")?.as_u64()?;
    Some(cm)
}

/// What one frame's record holds.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    pub frame: String,
    /// Whether the frame had a label (and so was scored).
    pub labelled: bool,
    /// None in an IPM-only run.
    pub network: Option<ConfusionMatrix>,
    pub ipm: ConfusionMatrix,
}

impl FrameRecord {
    pub fn to_json(&self) -> String {
        format!(
            "{{\"frame\": {}, \"labelled\": {}, \"network\": {}, \"ipm\": {}}}\n",
            json_str(&self.frame),
            self.labelled,
            self.network
                .as_ref()
                .map(matrix_json)
                .unwrap_or_else(|| "null".into()),
            matrix_json(&self.ipm)
        )
    }

    /// Reads a record of `frame` with `n` classes (a network matrix iff `has_net`); None when
    /// it is missing, unreadable or does not fit.
    pub fn read(path: &Path, frame: &str, n: usize, has_net: bool) -> Option<FrameRecord> {
        let text = std::fs::read_to_string(path).ok()?;
        let v: Value = serde_json::from_str(&text).ok()?;
        if v.get("frame")?.as_str()? != frame {
            return None;
        }
        let network = match v.get("network")? {
            Value::Null => None,
            m => Some(parse_matrix(m, n)?),
        };
        if network.is_some() != has_net {
            return None;
        }
        Some(FrameRecord {
            frame: frame.to_string(),
            labelled: v.get("labelled")?.as_bool()?,
            network,
            ipm: parse_matrix(v.get("ipm")?, n)?,
        })
    }
}

/// Whether `path` is a PNG that decodes completely to `width` x `height`.
pub fn png_complete(path: &Path, width: usize, height: usize) -> bool {
    matches!(read_rgb8(path), Ok(img) if img.width == width && img.height == height)
}
