//! Frame-latency measurement of a compiled [`Session`]: the code behind `examples/bench` and
//! (once it calls it) `run_onnx --bench`, so both time a frame the same way.
//!
//! A *frame* is what a user of the runtime pays per input: upload every input, one run (one
//! command buffer, one submit, wait), read every output back. GPU time alone comes from
//! timestamp queries around one pass holding every dispatch (as `execute` records them).

use std::collections::HashMap;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::gpu::profiler::Profiler;
use crate::session::Session;
use crate::tensor::Tensor;

/// Summary of repeated timings, in milliseconds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    /// Every sample in measurement order.
    pub samples_ms: Vec<f64>,
    pub median_ms: f64,
    pub p90_ms: f64,
    pub mean_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
}

/// The value at fraction `p` of an ascending slice, nearest rank `round((n - 1) p)`
/// (the rule `run_onnx --bench` uses, so medians compare exactly).
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

impl Stats {
    pub fn from_samples(samples_ms: Vec<f64>) -> Stats {
        let mut s = samples_ms.clone();
        s.sort_by(f64::total_cmp);
        let n = s.len().max(1) as f64;
        Stats {
            median_ms: percentile(&s, 0.5),
            p90_ms: percentile(&s, 0.9),
            mean_ms: s.iter().sum::<f64>() / n,
            min_ms: s.first().copied().unwrap_or(f64::NAN),
            max_ms: s.last().copied().unwrap_or(f64::NAN),
            samples_ms,
        }
    }
}

/// Inputs bound by session input index, and output tensors reused across frames, so the
/// timed loop allocates nothing.
pub struct Frame {
    inputs: Vec<(String, Tensor)>,
    outputs: Vec<Tensor>,
}

impl Frame {
    /// Checks that `feeds` names every session input exactly (by name; shapes are checked by
    /// `set_input` on the first frame).
    pub fn new(session: &Session, feeds: &HashMap<String, Tensor>) -> Result<Frame> {
        if let Some(extra) = feeds
            .keys()
            .find(|k| !session.inputs().iter().any(|i| &i.name == *k))
        {
            let names: Vec<&str> = session.inputs().iter().map(|i| i.name.as_str()).collect();
            return Err(Error::invalid(
                format!("input `{extra}`"),
                format!("the model has no such input (its inputs: {names:?})"),
            ));
        }
        let mut inputs = Vec::with_capacity(session.inputs().len());
        for info in session.inputs() {
            let t = feeds.get(&info.name).ok_or_else(|| {
                Error::invalid(
                    format!("input `{}`", info.name),
                    format!("is missing (shape {:?})", info.shape),
                )
            })?;
            inputs.push((info.name.clone(), t.clone()));
        }
        let outputs = (0..session.outputs().len())
            .map(|_| Tensor {
                shape: vec![],
                data: vec![],
            })
            .collect();
        Ok(Frame { inputs, outputs })
    }

    /// One frame: upload every input, run, read every output back.
    pub fn run(&mut self, session: &mut Session) -> Result<()> {
        for (name, t) in &self.inputs {
            session.set_input(name, t)?;
        }
        session.execute()?;
        for (k, o) in self.outputs.iter_mut().enumerate() {
            session.read_output_into(k, o)?;
        }
        Ok(())
    }

    /// The outputs of the last frame, in `session.outputs()` order.
    pub fn outputs(&self) -> &[Tensor] {
        &self.outputs
    }
}

/// `warmup` untimed frames, then `n` timed frames (wall clock, upload + run + read-back).
pub fn bench_frames(
    session: &mut Session,
    frame: &mut Frame,
    warmup: usize,
    n: usize,
) -> Result<Stats> {
    if n == 0 {
        return Err(Error::invalid("frames", "N must be at least 1"));
    }
    for _ in 0..warmup {
        frame.run(session)?;
    }
    let mut ms = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        frame.run(session)?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(Stats::from_samples(ms))
}

/// GPU time of `n` runs of the uploaded inputs: timestamps around one pass holding every
/// dispatch (no upload, no read-back).
pub fn bench_gpu(session: &Session, n: usize) -> Result<Stats> {
    let ctx = session.context();
    let prof = Profiler::new(ctx, 1)?;
    let dispatches = session.current_plan()?.dispatches();
    let mut ms = Vec::with_capacity(n);
    for _ in 0..n {
        ms.push(ctx.run_timed(dispatches, &prof)?);
    }
    Ok(Stats::from_samples(ms))
}

/// GPU time of one op kind over a profiled run.
#[derive(Clone, Debug, PartialEq)]
pub struct OpTime {
    /// The op (fused kinds keep their fused name, e.g. `Conv+Relu`).
    pub op: String,
    /// Dispatches of this op per run.
    pub count: usize,
    /// GPU ms per run, summed over its dispatches.
    pub total_ms: f64,
    /// Fraction of the profiled run's total.
    pub share: f64,
}

/// GPU time of one dispatch.
#[derive(Clone, Debug, PartialEq)]
pub struct DispatchTime {
    /// The graph step that issued it (`node (Op)`).
    pub node: String,
    /// The kernel's own label (variant and shape).
    pub kernel: String,
    pub op: String,
    pub ms: f64,
    /// Workgroups dispatched (x, y, z).
    pub workgroups: [u32; 3],
}

/// Per-op and per-dispatch GPU times.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Profile {
    /// Slowest op first.
    pub ops: Vec<OpTime>,
    /// Slowest dispatch first.
    pub dispatches: Vec<DispatchTime>,
    /// Sum over dispatches (each in its own pass, so a little above the one-pass GPU time).
    pub total_ms: f64,
    /// Profiled runs averaged.
    pub runs: usize,
}

/// The op of a dispatch label `node (Op)` (labels without that form are their own op).
pub fn op_of_label(label: &str) -> &str {
    label
        .rsplit_once(" (")
        .map(|(_, o)| o.trim_end_matches(')'))
        .unwrap_or(label)
}

/// Each dispatch timed in its own pass, `runs` times; per dispatch the median over runs.
pub fn profile(session: &Session, runs: usize) -> Result<Profile> {
    let ctx = session.context();
    let plan = session.current_plan()?;
    let dispatches = plan.dispatches();
    let runs = runs.max(1);
    let prof = Profiler::new(ctx, dispatches.len().max(1))?;
    let mut per: Vec<Vec<f64>> = vec![Vec::with_capacity(runs); dispatches.len()];
    for _ in 0..runs {
        let times = ctx.run_profiled(dispatches, &prof)?;
        for (i, (_, ms)) in times.into_iter().enumerate() {
            per[i].push(ms);
        }
    }
    let mut rows: Vec<DispatchTime> = dispatches
        .iter()
        .zip(per)
        .enumerate()
        .map(|(i, (d, mut v))| {
            v.sort_by(f64::total_cmp);
            let node = plan.labels.get(i).cloned().unwrap_or_default();
            DispatchTime {
                op: op_of_label(&node).to_string(),
                node,
                kernel: d.label.clone(),
                ms: percentile(&v, 0.5),
                workgroups: d.workgroups,
            }
        })
        .collect();
    let total_ms: f64 = rows.iter().map(|r| r.ms).sum();
    let mut by_op: HashMap<&str, (f64, usize)> = HashMap::new();
    for r in &rows {
        let e = by_op.entry(r.op.as_str()).or_default();
        e.0 += r.ms;
        e.1 += 1;
    }
    let mut ops: Vec<OpTime> = by_op
        .into_iter()
        .map(|(op, (ms, count))| OpTime {
            op: op.to_string(),
            count,
            total_ms: ms,
            share: ms / total_ms.max(1e-12),
        })
        .collect();
    ops.sort_by(|a, b| b.total_ms.total_cmp(&a.total_ms).then(a.op.cmp(&b.op)));
    rows.sort_by(|a, b| b.ms.total_cmp(&a.ms));
    Ok(Profile {
        ops,
        dispatches: rows,
        total_ms,
        runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_nearest_rank() {
        let s = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0];
        assert_eq!(percentile(&s, 0.5), 6.0); // round(4.5) = 5 (ties away from zero)
        assert_eq!(percentile(&s, 0.9), 9.0); // round(8.1) = 8
        assert_eq!(percentile(&s[..3], 0.5), 2.0);
        assert!(percentile(&[], 0.5).is_nan());
    }

    #[test]
    fn stats_keep_order_and_summarise() {
        let st = Stats::from_samples(vec![3.0, 1.0, 2.0]);
        assert_eq!(st.samples_ms, vec![3.0, 1.0, 2.0]);
        assert_eq!(
            (st.median_ms, st.min_ms, st.max_ms, st.mean_ms),
            (2.0, 1.0, 3.0, 2.0)
        );
    }

    #[test]
    fn op_from_label() {
        assert_eq!(op_of_label("enc.0.conv (Conv+Relu)"), "Conv+Relu");
        assert_eq!(op_of_label("upload"), "upload");
    }
}
