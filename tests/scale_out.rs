//! Scale-out (docs/scale_out.md): `--shard K/N`, `--resume` and `merge_bev` on a small
//! generated set (bevrt::synth, 6 frames) and the fixture network of tests/fixtures/run_bev.
//!
//! References: the single whole run of the same set (BEV and panel PNGs byte for byte,
//! metrics.json byte for byte after the merge).

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use bevrt::bev::Rig;
use bevrt::pipeline::merge::{merge, MergeOptions};
use bevrt::pipeline::{run, Log, OutputOptions, RunOptions, RunReport, Shard};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt-scale_out-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 6-frame labelled test split (000000 .. 000005: 2 frames in each of 3 shards).
fn generated_set(root: &Path) -> PathBuf {
    common::generated_split(root, 6, 91, false)
}

fn options(input: &Path, out: &Path, shard: Option<Shard>, resume: bool) -> RunOptions {
    let mut o = RunOptions::new(input);
    o.model = Some(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/run_bev/warp_net.onnx"),
    );
    o.threads = 2;
    o.log = Log::Off;
    o.output = Some(OutputOptions {
        dir: out.to_path_buf(),
        force: false,
        replace_own: false,
        panels: true,
    });
    o.shard = shard;
    o.resume = resume;
    o
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn assert_same_outputs(a: &Path, b: &Path, frame: &str) {
    for sub in ["bev", "panels"] {
        let f = format!("{sub}/{frame}.png");
        assert!(read(&a.join(&f)) == read(&b.join(&f)), "{f} differs");
    }
}

fn shard_run(set: &Path, out: &Path, k: u64, resume: bool) -> RunReport {
    let r = run(&options(
        set,
        out,
        Some(Shard { index: k, count: 3 }),
        resume,
    ))
    .unwrap();
    assert!(r.ok(), "{:?}", r.failed);
    r
}

#[test]
fn shards_resume_and_exact_merge() {
    let dir = temp("all");
    let set = generated_set(&dir);
    let whole_out = dir.join("whole");
    let whole = run(&options(&set, &whole_out, None, false)).unwrap();
    assert!(whole.ok() && whole.frames == 6, "{:?}", whole.failed);
    assert!(
        !whole_out.join("frames").exists(),
        "a plain run writes no records"
    );

    // 3 shards: disjoint, covering, the same bytes.
    let outs: Vec<PathBuf> = (0..3).map(|k| dir.join(format!("shard{k}"))).collect();
    let mut union = BTreeSet::new();
    for (k, out) in outs.iter().enumerate() {
        let r = shard_run(&set, out, k as u64, false);
        assert_eq!(r.frames, 2, "shard {k}: {:?}", r.frame_names);
        for f in &r.frame_names {
            assert!(Shard {
                index: k as u64,
                count: 3
            }
            .contains(f));
            assert!(union.insert(f.clone()), "frame {f} in two shards");
            assert_same_outputs(out, &whole_out, f);
            assert!(out.join(format!("frames/{f}.json")).is_file());
        }
    }
    assert_eq!(union.into_iter().collect::<Vec<_>>(), whole.frame_names);

    // The merge: metrics.json byte for byte the whole run's.
    let merged = dir.join("merged");
    let mopts = |inputs: Vec<PathBuf>, out: &Path| MergeOptions {
        inputs,
        out: out.to_path_buf(),
        force: false,
        set: Some(set.clone()),
        rig: Rig::default_dir(),
    };
    let m = merge(&mopts(outs.clone(), &merged)).unwrap();
    assert!(m.complete(), "{:?} {:?}", m.missing, m.missing_shards);
    let whole_metrics = std::fs::read_to_string(whole_out.join("metrics.json")).unwrap();
    assert!(whole_metrics.contains("\"network_confusion\": {\"counts\": [["));
    assert_eq!(
        std::fs::read_to_string(merged.join("metrics.json")).unwrap(),
        whole_metrics
    );
    let sc = (
        whole.scores.as_ref().unwrap(),
        m.report.scores.as_ref().unwrap(),
    );
    assert_eq!(
        sc.0.network.as_ref().unwrap().miou().to_bits(),
        sc.1.network.as_ref().unwrap().miou().to_bits()
    );
    assert_eq!(m.report.frame_names, whole.frame_names);
    let summary = std::fs::read_to_string(merged.join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(v["summary"]["frames"], 6);
    assert_eq!(
        v["summary"]["miou"].as_f64(),
        Some(sc.0.network.as_ref().unwrap().miou()).map(|x| (x * 1e4).round() / 1e4)
    );

    // --resume: a deleted BEV map and a truncated panel are redone, nothing else.
    let s1 = shard_run(&set, &outs[1], 1, true);
    assert_eq!((s1.frames, s1.resumed, s1.written), (2, 2, 0));
    let (gone, cut) = (&s1.frame_names[0], &s1.frame_names[1]);
    std::fs::remove_file(outs[1].join(format!("bev/{gone}.png"))).unwrap();
    let r = shard_run(&set, &outs[1], 1, true);
    assert_eq!((r.frames, r.resumed, r.written), (2, 1, 2));
    assert_same_outputs(&outs[1], &whole_out, gone);
    let panel = outs[1].join(format!("panels/{cut}.png"));
    let bytes = read(&panel);
    std::fs::write(&panel, &bytes[..bytes.len() / 2]).unwrap();
    let r = shard_run(&set, &outs[1], 1, true);
    assert_eq!((r.frames, r.resumed, r.written), (2, 1, 2));
    assert_same_outputs(&outs[1], &whole_out, cut);
    // Nothing to redo: every frame resumed, its stored scores counted.
    let r = shard_run(&set, &outs[1], 1, true);
    assert_eq!((r.frames, r.resumed, r.written), (2, 2, 0));
    assert_eq!(r.scores.as_ref().unwrap().frames, 2);
    let merged2 = dir.join("merged2");
    merge(&mopts(outs.clone(), &merged2)).unwrap();
    assert_eq!(
        std::fs::read_to_string(merged2.join("metrics.json")).unwrap(),
        whole_metrics
    );
    // Without --resume the shard's own folder is refused as before; --resume refuses a
    // folder holding other files.
    assert!(run(&options(
        &set,
        &outs[1],
        Some(Shard { index: 1, count: 3 }),
        false
    ))
    .is_err());
    std::fs::write(outs[1].join("notes.txt"), "mine").unwrap();
    let e = run(&options(
        &set,
        &outs[1],
        Some(Shard { index: 1, count: 3 }),
        true,
    ))
    .unwrap_err();
    assert!(e.to_string().contains("--resume"), "{e}");
    std::fs::remove_file(outs[1].join("notes.txt")).unwrap();

    // merge_bev names a duplicated frame (and writes nothing) and a missing one.
    let dup = dir.join("dup");
    let e = merge(&mopts(
        vec![outs[0].clone(), outs[1].clone(), whole_out.clone()],
        &dup,
    ))
    .unwrap_err()
    .to_string();
    let f = &s1.frame_names[0];
    assert!(
        e.contains(&format!(
            "frame `{f}` is in {} and {}",
            outs[1].display(),
            whole_out.display()
        )),
        "{e}"
    );
    assert!(!dup.join("metrics.json").exists());
    let part = dir.join("part");
    let m = merge(&mopts(vec![outs[0].clone(), outs[1].clone()], &part)).unwrap();
    let shard2: Vec<String> = whole
        .frame_names
        .iter()
        .filter(|f| Shard { index: 2, count: 3 }.contains(f))
        .cloned()
        .collect();
    assert_eq!(m.missing, shard2);
    assert_eq!(m.missing_shards, vec![Shard { index: 2, count: 3 }]);
    assert!(!m.complete());
    let summary = std::fs::read_to_string(part.join("summary.json")).unwrap();
    assert!(
        summary.contains(&format!(
            "frame `{}`: in none of the merged outputs (missing)",
            shard2[0]
        )),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Builds run_bev and merge_bev (release, as the tests run) and returns their folder.
fn built_examples() -> PathBuf {
    let status = std::process::Command::new(env!("CARGO"))
        .args([
            "build",
            "--release",
            "--quiet",
            "--example",
            "run_bev",
            "--example",
            "merge_bev",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(status.success());
    let exe = std::env::current_exe().unwrap();
    exe.parent()
        .and_then(|d| d.parent())
        .unwrap()
        .join("examples")
}

/// The binaries: a bad --shard is a clear error (exit 1); merge_bev's exit status.
#[test]
fn binaries_shard_errors_and_merge_exit_status() {
    let examples = built_examples();
    let dir = temp("bin");
    for bad in ["3/3", "1/0", "a/b"] {
        let o = std::process::Command::new(examples.join("run_bev"))
            .args(["--ipm", "--shard", bad, "--out"])
            .arg(dir.join("o"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("--shard") && err.contains(bad) && err.contains("K/N"),
            "{err}"
        );
    }
    let o = std::process::Command::new(examples.join("merge_bev"))
        .arg(dir.join("nothing-here"))
        .arg("--out")
        .arg(dir.join("m"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing-here"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// One deploy/slurm batch script run by bash with the environment Slurm gives an array task
/// (`task`: (id, min, max, count)); `shards`: BEV_SHARDS, if set.
fn sbatch(
    script: &str,
    set: &Path,
    out: &Path,
    task: Option<(u64, u64, u64, u64)>,
    shards: Option<u64>,
) -> std::process::Output {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("tests/fixtures/run_bev/warp_net.onnx");
    let mut c = std::process::Command::new("bash");
    c.arg(root.join("deploy/slurm").join(script))
        .env("BEV_INPUT", set)
        .env("BEV_OUT", out)
        .env("BEVRT_BIN", built_examples())
        .env(
            "BEV_ARGS",
            format!("--model {} --threads 2", model.display()),
        )
        .env_remove("BEV_SHARDS");
    for k in ["ID", "MIN", "MAX", "COUNT"] {
        c.env_remove(format!("SLURM_ARRAY_TASK_{k}"));
    }
    if let Some((id, min, max, count)) = task {
        c.env("SLURM_ARRAY_TASK_ID", id.to_string())
            .env("SLURM_ARRAY_TASK_MIN", min.to_string())
            .env("SLURM_ARRAY_TASK_MAX", max.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", count.to_string());
    }
    if let Some(n) = shards {
        c.env("BEV_SHARDS", n.to_string());
    }
    c.output().unwrap()
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// deploy/slurm without Slurm: array task K -> `--shard K/N` into OUT/K with --resume, N from
/// the whole array or BEV_SHARDS (a partial array without it is refused), and the merge job
/// over OUT/0..N-1 gives the whole run's metrics.json (tests/scale_out.rs above for the
/// outputs themselves; scripts/test_slurm.sh runs the same scripts on a real cluster).
#[test]
fn slurm_batch_scripts_map_tasks_to_shards_and_merge() {
    let dir = temp("slurm");
    let set = generated_set(&dir);
    let whole_out = dir.join("whole");
    let whole = run(&options(&set, &whole_out, None, false)).unwrap();
    assert!(whole.ok(), "{:?}", whole.failed);
    let out = dir.join("out");
    let ok = |o: &std::process::Output| {
        assert!(
            o.status.success(),
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    };

    // Tasks 0 and 1 of the whole array 0-2: N = 3 from the array.
    for k in 0..2 {
        ok(&sbatch(
            "run_bev.sbatch",
            &set,
            &out,
            Some((k, 0, 2, 3)),
            None,
        ));
        let v = summary(&out.join(k.to_string()));
        assert_eq!(v["shard"]["index"], k);
        assert_eq!(v["shard"]["count"], 3);
        let names: Vec<&str> = v["frame_names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_str().unwrap())
            .collect();
        let expected: Vec<&str> = whole
            .frame_names
            .iter()
            .map(String::as_str)
            .filter(|f| Shard { index: k, count: 3 }.contains(f))
            .collect();
        assert_eq!(names, expected, "task {k}");
        for f in names {
            assert_same_outputs(&out.join(k.to_string()), &whole_out, f);
        }
    }
    // The merge before task 2 ran: merge_bev names the missing folder, merges nothing.
    let o = sbatch("merge_bev.sbatch", &set, &out, None, Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&out.join("2").display().to_string()), "{err}");
    assert!(!out.join("merged/metrics.json").exists());
    // A re-submitted single task (`--array=2`) cannot tell N: refused without BEV_SHARDS.
    let o = sbatch("run_bev.sbatch", &set, &out, Some((2, 2, 2, 1)), None);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("set BEV_SHARDS=N"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out.join("2").exists());
    ok(&sbatch(
        "run_bev.sbatch",
        &set,
        &out,
        Some((2, 2, 2, 1)),
        Some(3),
    ));
    assert_eq!(summary(&out.join("2"))["shard"]["index"], 2);
    // A task run again (requeued, preempted) resumes every frame it had completed.
    ok(&sbatch(
        "run_bev.sbatch",
        &set,
        &out,
        Some((1, 0, 2, 3)),
        None,
    ));
    let v = summary(&out.join("1"));
    assert_eq!(v["resumed"], v["summary"]["frames"]);
    // The merge job: the whole run's metrics.json, byte for byte.
    ok(&sbatch("merge_bev.sbatch", &set, &out, None, Some(3)));
    assert_eq!(
        std::fs::read_to_string(out.join("merged/metrics.json")).unwrap(),
        std::fs::read_to_string(whole_out.join("metrics.json")).unwrap()
    );
    assert_eq!(
        summary(&out.join("merged"))["frame_names"],
        summary(&whole_out)["frame_names"]
    );
    // Outside an array the run script refuses to start.
    let o = sbatch("run_bev.sbatch", &set, &out, None, Some(3));
    assert_eq!(o.status.code(), Some(1));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Frames in flight (`in_flight`: several network streams, each its own session and GPU
/// queue) give the same bytes as one stream: every PNG and metrics.json.
#[test]
fn frames_in_flight_give_identical_outputs() {
    let dir = temp("inflight");
    let set = generated_set(&dir);
    let mut runs = Vec::new();
    // 0: the default, one stream for a set under IN_FLIGHT_MIN_FRAMES frames.
    for (n, streams) in [(0, 1), (3, 3)] {
        let out = dir.join(format!("streams{n}"));
        let mut o = options(&set, &out, None, false);
        o.in_flight = n;
        let r = run(&o).unwrap();
        assert!(r.ok() && r.frames == 6, "{:?}", r.failed);
        assert_eq!(r.network_streams, streams);
        runs.push((out, r));
    }
    let ((one, r1), (three, r3)) = (&runs[0], &runs[1]);
    assert_eq!(r1.frame_names, r3.frame_names);
    for f in &r1.frame_names {
        assert_same_outputs(three, one, f);
    }
    assert_eq!(
        std::fs::read_to_string(three.join("metrics.json")).unwrap(),
        std::fs::read_to_string(one.join("metrics.json")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
