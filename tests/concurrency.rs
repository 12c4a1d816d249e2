//! Concurrency (docs/reliability.md "Concurrency"): `Session` is `Send` (and `Sync`, so an
//! `Arc<Mutex<Session>>` or a session moved into a worker thread both work), two sessions on two
//! threads over one device give the outputs of serial runs bit for bit, and `run_bev` writes the
//! same files byte for byte with 1, 2 and 8 worker threads.

mod common;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use bevrt::internals::gpu::Context;
use bevrt::onnx::npy;
use bevrt::pipeline::{run, Log, OutputOptions, RunOptions};
use bevrt::session::{Session, SessionOptions};
use bevrt::tensor::Tensor;

/// Compile-time: a failure here is a build error, not a test failure.
const _: () = {
    const fn send_and_sync<T: Send + Sync>() {}
    send_and_sync::<Session>();
    send_and_sync::<Context>();
};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt-concurrency-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

type Outputs = HashMap<String, Tensor>;

/// The golden unet_tiny model's inputs, each value scaled by `scale` (two different input sets
/// make a mix-up between the threads visible).
fn unet_inputs(s: &Session, scale: f32) -> Outputs {
    let dir = root().join("tests/fixtures/golden/unet_tiny");
    s.inputs()
        .iter()
        .map(|i| {
            let mut t = npy::read(&dir.join(format!("{}.npy", i.name)), false)
                .unwrap_or_else(|e| panic!("{}: {e}", i.name))
                .to_tensor();
            t.data.iter_mut().for_each(|v| *v *= scale);
            (i.name.clone(), t)
        })
        .collect()
}

fn assert_bit_identical(got: &Outputs, want: &Outputs, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: outputs");
    for (k, w) in want {
        let g = &got[k];
        assert_eq!(g.shape, w.shape, "{what}: {k} shape");
        let same = g
            .data
            .iter()
            .zip(&w.data)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{what}: output {k} differs from the serial run");
    }
}

#[test]
fn two_sessions_on_two_threads_match_serial_runs() {
    let model = root().join("tests/fixtures/golden/unet_tiny.onnx");
    // One device for both sessions, its own so that the other tests do not share it.
    let ctx = Arc::new(Context::new().expect("adapter"));
    let opts = SessionOptions {
        context: Some(ctx.clone()),
        ..Default::default()
    };
    let mut a = Session::load_with(&model, &opts).expect("load a");
    let mut b = Session::load_with(&model, &opts).expect("load b");
    let (xa, xb) = (unet_inputs(&a, 1.0), unet_inputs(&b, 0.5));
    let want_a = a.run(&xa).expect("serial a");
    let want_b = b.run(&xb).expect("serial b");
    assert!(
        want_a
            .values()
            .zip(want_b.values())
            .any(|(p, q)| p.data != q.data),
        "the two input sets must give different outputs"
    );
    const RUNS: usize = 6;
    let worker = |mut s: Session, x: Outputs| {
        std::thread::spawn(move || {
            let outs: Vec<Outputs> = (0..RUNS).map(|_| s.run(&x).expect("run")).collect();
            outs
        })
    };
    let (ta, tb) = (worker(a, xa), worker(b, xb));
    let (got_a, got_b) = (ta.join().expect("thread a"), tb.join().expect("thread b"));
    for (i, (ga, gb)) in got_a.iter().zip(&got_b).enumerate() {
        assert_bit_identical(ga, &want_a, &format!("session a, run {i}"));
        assert_bit_identical(gb, &want_b, &format!("session b, run {i}"));
    }
}

/// A 5-frame labelled test split, one frame fewer than 2 x 2 + 2 buffers of the 2-thread pool.
fn generated_set(root: &Path) -> PathBuf {
    common::generated_split(root, 5, 18, false)
}

/// Every file below `dir` (relative path -> bytes), but summary.json, which holds timings.
fn outputs(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n != "summary.json") {
                let rel = p.strip_prefix(dir).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn run_bev_writes_the_same_files_with_1_2_and_8_threads() {
    let dir = temp("threads");
    let set = generated_set(&dir);
    let mut first: Option<BTreeMap<PathBuf, Vec<u8>>> = None;
    for threads in [1, 2, 8] {
        let out = dir.join(format!("out{threads}"));
        let mut o = RunOptions::new(&set);
        o.model = Some(root().join("tests/fixtures/run_bev/warp_net.onnx"));
        o.threads = threads;
        o.log = Log::Off;
        o.output = Some(OutputOptions {
            dir: out.clone(),
            force: false,
            replace_own: false,
            panels: true,
        });
        let r = run(&o).unwrap();
        assert!(r.ok(), "{threads} threads: {:?}", r.failed);
        assert_eq!(r.frames, 5);
        let files = outputs(&out);
        assert!(files.contains_key(Path::new("metrics.json")));
        assert!(files.contains_key(Path::new("bev/000004.png")));
        assert!(files.contains_key(Path::new("panels/000004.png")));
        match &first {
            None => first = Some(files),
            Some(f) => {
                let names = |m: &BTreeMap<PathBuf, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
                assert_eq!(names(&files), names(f), "{threads} threads: file names");
                for (p, bytes) in f {
                    assert!(
                        &files[p] == bytes,
                        "{threads} threads: {} differs from the 1-thread run",
                        p.display()
                    );
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
