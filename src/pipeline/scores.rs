//! Scores of a run: one confusion matrix for the network and one for the IPM baseline, summed
//! over every labelled frame, on the network's output grid; their JSON and table forms.

use crate::bev::metrics::ConfusionMatrix;

#[derive(Debug, Clone)]
pub struct Scores {
    pub class_names: Vec<String>,
    /// Labelled frames scored.
    pub frames: usize,
    /// None in an IPM-only run.
    pub network: Option<ConfusionMatrix>,
    pub ipm: ConfusionMatrix,
    /// `evaluate --rgb`: the segmenter's input classes against the split's class images,
    /// per camera pixel at the photos' native size (input palette order).
    pub segmenter: Option<ConfusionMatrix>,
}

/// A finite number as JSON, NaN/inf as null (a class absent from labels and predictions).
pub fn json_f64(x: f64) -> String {
    if x.is_finite() {
        // Four decimals of a percentage are plenty and keep the line readable.
        let r = (x * 1e4).round() / 1e4;
        serde_json::Number::from_f64(if r == 0.0 { 0.0 } else { r })
            .map(|n| n.to_string())
            .unwrap_or_else(|| "null".into())
    } else {
        "null".into()
    }
}

pub fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

impl Scores {
    pub fn new(class_names: Vec<String>, with_network: bool) -> Scores {
        let n = class_names.len();
        Scores {
            class_names,
            frames: 0,
            network: with_network.then(|| ConfusionMatrix::new(n)),
            ipm: ConfusionMatrix::new(n),
            segmenter: None,
        }
    }

    pub fn merge(&mut self, other: &Scores) -> crate::Result<()> {
        self.frames += other.frames;
        self.ipm.merge(&other.ipm)?;
        if let (Some(a), Some(b)) = (self.network.as_mut(), other.network.as_ref()) {
            a.merge(b)?;
        }
        if let Some(b) = &other.segmenter {
            self.segmenter
                .get_or_insert_with(|| ConfusionMatrix::new(b.n))
                .merge(b)?;
        }
        Ok(())
    }

    /// `{"miou": .., "iou": {"road": .., ...}}` (percent, classes in palette order).
    pub fn matrix_json(&self, cm: &ConfusionMatrix) -> String {
        let iou = cm.iou();
        let per: Vec<String> = self
            .class_names
            .iter()
            .zip(&iou)
            .map(|(n, v)| format!("{}: {}", json_str(n), json_f64(*v)))
            .collect();
        format!(
            "{{\"miou\": {}, \"iou\": {{{}}}}}",
            json_f64(cm.miou()),
            per.join(", ")
        )
    }

    /// metrics.json: `{"frames": N, "network": {"miou", "iou"}, "ipm": {..}, "classes": [..],
    /// "network_confusion": {"counts": [[..]], "ignored": k}, "ipm_confusion": {..}}`; the
    /// confusion matrices are `counts[label][prediction]` (what `merge_bev` sums).
    pub fn metrics_json(&self) -> String {
        let mut f = vec![format!("\"frames\": {}", self.frames)];
        if let Some(n) = &self.network {
            f.push(format!("\"network\": {}", self.matrix_json(n)));
        }
        f.push(format!("\"ipm\": {}", self.matrix_json(&self.ipm)));
        let names: Vec<String> = self.class_names.iter().map(|n| json_str(n)).collect();
        f.push(format!("\"classes\": [{}]", names.join(", ")));
        if let Some(n) = &self.network {
            f.push(format!(
                "\"network_confusion\": {}",
                super::records::matrix_json(n)
            ));
        }
        f.push(format!(
            "\"ipm_confusion\": {}",
            super::records::matrix_json(&self.ipm)
        ));
        format!("{{{}}}", f.join(", "))
    }

    /// A per-class IoU table (percent), network and IPM side by side.
    pub fn table(&self) -> String {
        let width = self
            .class_names
            .iter()
            .map(|n| n.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let cell = |v: f64| {
            if v.is_finite() {
                format!("{v:>8.2}")
            } else {
                format!("{:>8}", "-")
            }
        };
        let net = self.network.as_ref().map(|c| c.iou());
        let ipm = self.ipm.iou();
        let mut s = format!("{:<width$}  {:>8}  {:>8}\n", "class", "network", "IPM");
        for (i, name) in self.class_names.iter().enumerate() {
            let n = net
                .as_ref()
                .map(|v| cell(v[i]))
                .unwrap_or_else(|| format!("{:>8}", "-"));
            s.push_str(&format!("{name:<width$}  {n}  {}\n", cell(ipm[i])));
        }
        let nm = self
            .network
            .as_ref()
            .map(|c| cell(c.miou()))
            .unwrap_or_else(|| format!("{:>8}", "-"));
        s.push_str(&format!(
            "{:<width$}  {nm}  {}\n",
            "mIoU",
            cell(self.ipm.miou())
        ));
        s.push_str(&format!(
            "(IoU in percent over {} frames, one confusion matrix per model)",
            self.frames
        ));
        s
    }
}
