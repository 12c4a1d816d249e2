//! Stage 3 of a run, the worker pipeline:
//!
//!   decode workers (N threads)    [`decode_frame`]: read the PNGs, palette-encode (`--rgb`:
//!                                 segment the RGB frame instead), crop + resize to the network
//!                                 grid, one-hot, IPM baseline, label
//!   network stage (caller thread) one session run per frame, as soon as a frame is decoded;
//!                                 with several network streams (frames in flight), one
//!                                 thread per stream, each its own session and GPU queue
//!   encode workers (N threads)    [`encode_frame`]: argmax, scores, palette PNG, panel PNG
//!                                 (atomic writes)
//!
//! Frames travel between the stages in recycled buffers ([`Slot`], a fixed pool of `2N + 2`),
//! so the steady state allocates nothing per frame beyond the PNG codec's own buffers, and the
//! network stage never waits on the disk while decoded frames are queued. A frame that fails
//! at a stage carries its [`FrameError`] in its slot through the later stages (which skip it)
//! into the [`Outcomes`]; every other frame is still processed.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Mutex;
use std::thread::{Scope, ScopedJoinHandle};
use std::time::Instant;

use super::decode::{decode_frame, DecodeScratch};
use super::encode::{encode_frame, EncodeState, Outputs};
use super::network::BevNetwork;
use super::report::{FrameError, FrameTotals, Outcomes, Stage};
use super::run::Log;
use super::scores::Scores;
use super::validate::Setup;
use crate::bev::frames::Frame;
use crate::bev::metrics::ConfusionMatrix;
use crate::{Error, Result};

/// One frame's buffers; a fixed number of these circulate through the stages.
#[derive(Default)]
pub(super) struct Slot {
    pub(super) index: usize,
    pub(super) name: String,
    /// Network input: [cameras][C][H][W] (the network's camera input size).
    pub(super) one_hot: Vec<f32>,
    /// Per network camera, input classes on the network grid (for the panel).
    pub(super) cams: Vec<Vec<u8>>,
    /// `--rgb`: per network camera, the RGB frame on the network grid (RGB8, for the panel).
    pub(super) rgb_cams: Vec<Vec<u8>>,
    pub(super) ipm: Vec<u8>,
    pub(super) label: Vec<u8>,
    pub(super) has_label: bool,
    pub(super) logits: Vec<f32>,
    pub(super) net: Vec<u8>,
    pub(super) rgb: Vec<u8>,
    pub(super) png: Vec<u8>,
    pub(super) warnings: Vec<String>,
    /// Why the frame was given up, from the stage that gave it up on.
    pub(super) error: Option<FrameError>,
    pub(super) network_ms: f64,
    /// `score_segmenter`: this frame's segmenter confusion (input classes, all cameras).
    pub(super) seg_conf: Option<ConfusionMatrix>,
}

impl Slot {
    /// Ready for frame `index` of the set: its name, no warnings, no error.
    fn reset(&mut self, index: usize, name: &str) {
        self.index = index;
        self.name.clear();
        self.name.push_str(name);
        self.warnings.clear();
        self.error = None;
        self.network_ms = 0.0;
    }
}

/// The progress bar (frames/s) and the lines a run prints to stderr while frames run.
pub(super) struct Progress {
    bar: indicatif::ProgressBar,
    log: Log,
}

impl Progress {
    /// `show`: draw the bar on stderr; `log`: which lines to print.
    pub(super) fn new(show: bool, log: Log, frames: usize) -> Progress {
        let bar = if show {
            let pb = indicatif::ProgressBar::new(frames as u64);
            pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} frames  {per_sec}  eta {eta}",
            ) {
                pb.set_style(style);
            }
            pb
        } else {
            indicatif::ProgressBar::hidden()
        };
        Progress { bar, log }
    }

    fn warning(&self, w: &str) {
        if self.log.warnings() {
            self.bar.suspend(|| eprintln!("warning: {w}"));
        }
    }

    fn failure(&self, e: &FrameError) {
        if self.log.errors() {
            self.bar.suspend(|| eprintln!("{}", e.log_line()));
        }
    }
}

/// What the worker pipeline shares read-only between its threads.
pub(super) struct Work<'a> {
    pub setup: &'a Setup,
    pub frames: &'a [Frame],
    pub out: Option<&'a Outputs>,
    pub progress: &'a Progress,
    pub class_names: Vec<String>,
    pub has_net: bool,
    /// Worker threads per CPU stage; 0 = one per CPU core (at most 8).
    pub threads: usize,
}

fn worker_count(threads: usize) -> usize {
    if threads > 0 {
        return threads.min(64);
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(2)
        .clamp(1, 8)
}

/// Runs every frame through decode -> network -> encode; the scores, files written, timings
/// and what each frame came to. `networks`: the network's streams (none: IPM only).
pub(super) fn run_frames(work: &Work<'_>, networks: &mut [BevNetwork]) -> Result<FrameTotals> {
    let workers = worker_count(work.threads);
    let next = AtomicUsize::new(0);
    let (free_tx, free_rx) = channel::<Slot>();
    for _ in 0..2 * workers + 2 {
        let _ = free_tx.send(Slot::default());
    }
    let free_rx = Mutex::new(free_rx);
    let (decoded_tx, decoded_rx) = channel::<Slot>();
    let (encode_tx, encode_rx) = channel::<Slot>();
    let encode_rx = Mutex::new(encode_rx);
    let outcomes = Mutex::new(Outcomes::default());
    let start = Instant::now();
    let (encoded, (net_ms_total, net_runs)) = std::thread::scope(|s| {
        let (next, free_rx, encode_rx, outcomes) = (&next, &free_rx, &encode_rx, &outcomes);
        let decoders = spawn_workers(s, workers, &decoded_tx, move |tx| {
            decode_worker(work, next, free_rx, tx)
        });
        drop(decoded_tx);
        let encoders = spawn_workers(s, workers, &free_tx, move |tx| {
            encode_worker(work, encode_rx, tx, outcomes)
        });
        // Only the encoders return slots: when they are gone, the decoders must not wait.
        drop(free_tx);
        let net = network_streams(networks, decoded_rx, encode_tx);
        (join(decoders, encoders), net)
    });
    work.progress.bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let mut scores = Scores::new(work.class_names.clone(), work.has_net);
    let mut written = 0;
    for st in encoded {
        let st = st?;
        scores.merge(&st.scores)?;
        written += st.written;
    }
    let outcomes = outcomes
        .into_inner()
        .map_err(|_| Error::invalid("run_bev", "results poisoned"))?;
    Ok(FrameTotals {
        outcomes,
        scores,
        written,
        seconds,
        net_ms_total,
        net_runs,
    })
}

/// `n` threads running `worker`, each with its own clone of `tx`.
fn spawn_workers<'scope, T: Send + 'scope, R: Send + 'scope>(
    s: &'scope Scope<'scope, '_>,
    n: usize,
    tx: &Sender<T>,
    worker: impl Fn(Sender<T>) -> R + Send + Copy + 'scope,
) -> Vec<ScopedJoinHandle<'scope, R>> {
    (0..n)
        .map(|_| {
            let tx = tx.clone();
            s.spawn(move || worker(tx))
        })
        .collect()
}

/// A decode worker: takes the next frame and a free slot until either runs out.
fn decode_worker(
    work: &Work<'_>,
    next: &AtomicUsize,
    free_rx: &Mutex<Receiver<Slot>>,
    decoded_tx: Sender<Slot>,
) {
    let mut scratch = DecodeScratch::default();
    loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        if i >= work.frames.len() {
            break;
        }
        let slot = free_rx.lock().ok().and_then(|rx| rx.recv().ok());
        let Some(mut slot) = slot else { break };
        slot.reset(i, &work.frames[i].name);
        if let Err(e) = decode_frame(work.setup, &work.frames[i], &mut slot, &mut scratch) {
            slot.error = Some(FrameError::new(&slot.name, Stage::Decode, e));
        }
        if decoded_tx.send(slot).is_err() {
            break;
        }
    }
}

/// The network stage: one stream on the caller's thread, or one thread per stream taking
/// the next decoded frame, so that several frames are in flight on their own GPU queues (on
/// lavapipe a single frame's chain of dispatches leaves cores idle at every barrier; a second
/// frame fills them). Which stream runs a frame does not matter: the streams run the same
/// kernels (`BevNetwork::another_stream`) and the encoders' sums do not depend on order.
/// The total network time (ms) and the number of runs.
fn network_streams(
    networks: &mut [BevNetwork],
    decoded_rx: Receiver<Slot>,
    encode_tx: Sender<Slot>,
) -> (f64, usize) {
    match networks {
        [] => network_stage(None, || decoded_rx.recv().ok(), encode_tx),
        [one] => network_stage(Some(one), || decoded_rx.recv().ok(), encode_tx),
        many => {
            let rx = Mutex::new(decoded_rx);
            let rx = &rx;
            std::thread::scope(|s| {
                let streams: Vec<_> = many
                    .iter_mut()
                    .map(|net| {
                        let tx = encode_tx.clone();
                        s.spawn(move || {
                            let next = || rx.lock().ok().and_then(|r| r.recv().ok());
                            network_stage(Some(net), next, tx)
                        })
                    })
                    .collect();
                drop(encode_tx);
                streams
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .fold((0.0, 0), |(ms, n), (m, k)| (ms + m, n + k))
            })
        }
    }
}

/// One network stream: frames as `next` hands them out, in the order they finish decoding.
/// Its network time (ms) and number of runs.
fn network_stage(
    mut network: Option<&mut BevNetwork>,
    mut next: impl FnMut() -> Option<Slot>,
    encode_tx: Sender<Slot>,
) -> (f64, usize) {
    let (mut net_ms_total, mut net_runs) = (0.0, 0usize);
    while let Some(mut slot) = next() {
        if slot.error.is_none() {
            if let Some(net) = network.as_mut() {
                let t = Instant::now();
                match net.run(&slot.one_hot, &mut slot.logits) {
                    Ok(()) => {
                        slot.network_ms = t.elapsed().as_secs_f64() * 1e3;
                        net_ms_total += slot.network_ms;
                        net_runs += 1;
                    }
                    Err(e) => slot.error = Some(FrameError::new(&slot.name, Stage::Network, e)),
                }
            }
        }
        if encode_tx.send(slot).is_err() {
            break;
        }
    }
    (net_ms_total, net_runs)
}

/// An encode worker: encodes each frame (unless an earlier stage gave it up), prints its
/// warnings and failure, records its outcome and returns the slot to the pool.
fn encode_worker(
    work: &Work<'_>,
    encode_rx: &Mutex<Receiver<Slot>>,
    free_tx: Sender<Slot>,
    outcomes: &Mutex<Outcomes>,
) -> Result<EncodeState> {
    let mut st = EncodeState::new(work.class_names.clone(), work.has_net);
    loop {
        let slot = encode_rx.lock().ok().and_then(|rx| rx.recv().ok());
        let Some(mut slot) = slot else { break };
        for w in &slot.warnings {
            work.progress.warning(w);
        }
        if slot.error.is_none() {
            if let Err(e) = encode_frame(work, &mut slot, &mut st) {
                slot.error = Some(FrameError::new(&slot.name, Stage::Encode, e));
            }
        }
        if let Some(e) = &slot.error {
            work.progress.failure(e);
        }
        if let Ok(mut r) = outcomes.lock() {
            r.record(slot.index, slot.error.take(), &slot.warnings);
        }
        work.progress.bar.inc(1);
        let _ = free_tx.send(slot);
    }
    Ok(st)
}

/// Joins the workers: a panicked decoder is an error, then each encoder's state.
fn join(
    decoders: Vec<ScopedJoinHandle<'_, ()>>,
    encoders: Vec<ScopedJoinHandle<'_, Result<EncodeState>>>,
) -> Vec<Result<EncodeState>> {
    let mut results = Vec::new();
    for d in decoders {
        if d.join().is_err() {
            results.push(Err(Error::invalid("run_bev", "a decode worker panicked")));
        }
    }
    for h in encoders {
        results.push(
            h.join()
                .unwrap_or_else(|_| Err(Error::invalid("run_bev", "an encode worker panicked"))),
        );
    }
    results
}
