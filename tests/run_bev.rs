//! run_bev: the pipeline library (bevrt::pipeline::run) on the fixture set of
//! tests/fixtures/run_bev (see make_fixtures.py there), and one smoke test of the built example.
//!
//! References: `expected/` holds onnxruntime's argmax of warp_net.onnx on set/ (preprocessing
//! written in Python from the notes); the IPM-only runs are compared with the sequential
//! `bev::ipm::run_set`.

use std::path::{Path, PathBuf};

use bevrt::bev::imageio::read_rgb8;
use bevrt::pipeline::{run, Log, OutputOptions, RunOptions, RunReport};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/run_bev")
}

/// A fresh, empty temporary folder for one test.
fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt-run_bev-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let t = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &t);
        } else {
            std::fs::copy(&p, &t).unwrap();
        }
    }
}

/// A copy of the fixture set to damage.
fn fixture_set(dir: &Path) -> PathBuf {
    let set = dir.join("set");
    copy_dir(&fixtures().join("set"), &set);
    set
}

/// Every file below `dir` with its bytes (to prove a folder was not touched).
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn options(input: &Path, out: &Path, model: bool) -> RunOptions {
    let mut o = RunOptions::new(input);
    o.model = model.then(|| fixtures().join("warp_net.onnx"));
    o.ipm_size = Some((64, 128));
    o.threads = 2;
    o.log = Log::Off;
    o.output = Some(OutputOptions {
        dir: out.to_path_buf(),
        force: false,
        replace_own: false,
        panels: true,
    });
    o
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect(),
        Err(_) => Vec::new(),
    };
    v.sort();
    v
}

/// Share of equal pixels of two RGB images of the same size.
fn agreement(a: &Path, b: &Path) -> f64 {
    let (x, y) = (read_rgb8(a).unwrap(), read_rgb8(b).unwrap());
    assert_eq!(
        (x.width, x.height),
        (y.width, y.height),
        "{} vs {}",
        a.display(),
        b.display()
    );
    let same = x
        .data
        .chunks(3)
        .zip(y.data.chunks(3))
        .filter(|(p, q)| p == q)
        .count();
    same as f64 / (x.width * x.height) as f64
}

fn assert_no_temp_files(dir: &Path) {
    for (p, _) in snapshot(dir) {
        let n = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            !n.contains(".tmp"),
            "temporary file left behind: {}",
            p.display()
        );
    }
}

fn ipm_reference(input: &Path, dir: &Path) -> PathBuf {
    let out = dir.join("reference");
    let rig = bevrt::bev::Rig::load_default().unwrap();
    let r =
        bevrt::bev::ipm::run_set(&rig, input, &out, Some((64, 128)), false, None, false).unwrap();
    assert!(!r.written.is_empty());
    out
}

#[test]
fn network_output_matches_onnxruntime() {
    let dir = temp("network");
    let input = fixtures().join("set");
    let before = snapshot(&input);
    let out = dir.join("out");
    let report = run(&options(&input, &out, true)).unwrap();
    assert!(report.ok(), "{:?}", report.failed);
    assert_eq!(report.frames, 2);
    assert_eq!(report.size, (64, 128));
    for stem in ["0000", "0001"] {
        let got = out.join("bev").join(format!("{stem}.png"));
        let want = fixtures().join("expected").join(format!("{stem}.png"));
        let a = agreement(&got, &want);
        assert!(
            a >= 0.999,
            "frame {stem}: {:.4} of cells agree with onnxruntime",
            a
        );
        let panel = read_rgb8(&out.join("panels").join(format!("{stem}.png"))).unwrap();
        let layout = bevrt::pipeline::panel::PanelLayout::new(64, 128);
        assert_eq!((panel.width, panel.height), (layout.width, layout.height));
    }
    // Scores: the network and the baseline on the same labelled frames.
    let sc = report.scores.as_ref().expect("labels exist");
    assert_eq!(sc.frames, 2);
    let net = sc.network.as_ref().unwrap();
    assert_eq!(net.total() + net.ignored, 2 * 64 * 128);
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["frames"], 2);
    let miou = metrics["network"]["miou"].as_f64().unwrap();
    assert!((miou - net.miou()).abs() < 1e-3);
    assert!(
        metrics["ipm"]["iou"]["road"].as_f64().unwrap() > 50.0,
        "{metrics}"
    );
    assert!(report.summary_line().contains("mIoU"));
    let js: serde_json::Value = serde_json::from_str(&report.summary_json()).unwrap();
    assert_eq!(js["frames"], 2);
    assert_eq!(js["failed"], 0);
    assert_eq!(before, snapshot(&input), "the input folder was written");
    assert_no_temp_files(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ipm_only_matches_the_sequential_baseline() {
    let dir = temp("ipm");
    let input = fixtures().join("set");
    let out = dir.join("out");
    let mut o = options(&input, &out, false);
    o.threads = 3;
    let report = run(&o).unwrap();
    assert!(report.ok());
    assert_eq!(report.frames, 2);
    assert_eq!(
        files_in(&out),
        vec![
            ".bevrt-run_bev",
            "ipm",
            "metrics.json",
            "panels",
            "summary.json"
        ]
    );
    let reference = ipm_reference(&input, &dir);
    for stem in ["0000", "0001"] {
        let a = agreement(
            &out.join("ipm").join(format!("{stem}.png")),
            &reference.join(format!("{stem}.png")),
        );
        assert_eq!(a, 1.0, "frame {stem}");
    }
    let sc = report.scores.unwrap();
    assert!(sc.network.is_none());
    assert!(sc.ipm.miou() > 10.0);
    // --limit, one thread, no panels: the first frame only, the same bytes.
    let out1 = dir.join("out1");
    let mut o = options(&input, &out1, false);
    o.threads = 1;
    o.limit = Some(1);
    o.output.as_mut().unwrap().panels = false;
    let report = run(&o).unwrap();
    assert_eq!(report.frame_names, vec!["0000"]);
    assert_eq!(
        files_in(&out1),
        vec![".bevrt-run_bev", "ipm", "metrics.json", "summary.json"]
    );
    assert_eq!(
        std::fs::read(out1.join("ipm/0000.png")).unwrap(),
        std::fs::read(out.join("ipm/0000.png")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn corrupt_image_skips_only_its_frame() {
    let dir = temp("corrupt");
    let input = fixture_set(&dir);
    let bad = input.join("front").join("0001.png");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap(); // truncated
    let garbage = input.join("rear").join("0000.png");
    let out = dir.join("out");
    let report = run(&options(&input, &out, false)).unwrap();
    assert_eq!(report.frames, 1);
    assert_eq!(report.failed.len(), 1, "{:?}", report.failed);
    assert_eq!(report.failed[0].frame, "0001");
    assert!(
        report.failed[0]
            .message()
            .contains(&bad.display().to_string()),
        "{}",
        report.failed[0].message()
    );
    assert_eq!(files_in(&out.join("ipm")), vec!["0000.png"]);
    assert_eq!(files_in(&out.join("panels")), vec!["0000.png"]);
    assert!(!report.ok());
    // Garbage (not a PNG at all) is named as well.
    std::fs::write(&garbage, b"not a png").unwrap();
    let mut o = options(&input, &out, false);
    o.output.as_mut().unwrap().force = true;
    let report = run(&o).unwrap();
    assert_eq!(report.frames, 0);
    assert_eq!(report.failed.len(), 2);
    assert!(report
        .failed
        .iter()
        .any(|f| f.message().contains(&garbage.display().to_string())));
    assert_no_temp_files(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn missing_camera_file_is_named_and_skipped() {
    let dir = temp("missing");
    let input = fixture_set(&dir);
    std::fs::remove_file(input.join("left").join("0000.png")).unwrap();
    let out = dir.join("out");
    let report = run(&options(&input, &out, false)).unwrap();
    assert_eq!(report.frames, 1);
    assert_eq!(report.failed.len(), 1);
    assert_eq!(report.failed[0].frame, "0000");
    assert!(
        report.failed[0].message().contains("left/0000.png"),
        "{}",
        report.failed[0].message()
    );
    assert_eq!(files_in(&out.join("ipm")), vec!["0001.png"]);
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("left/0000.png"));
    // A missing label is a warning only: the frame is written and not scored.
    std::fs::remove_file(input.join("bev+occlusion").join("0001.png")).unwrap();
    let out2 = dir.join("out2");
    let report = run(&options(&input, &out2, false)).unwrap();
    assert_eq!(report.frames, 1);
    assert!(
        report.warnings.iter().any(|w| w.contains("0001")),
        "{:?}",
        report.warnings
    );
    assert!(report.scores.is_none());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Writes `img` resized (nearest) to `w x h`.
fn resize_png(path: &Path, w: usize, h: usize) {
    let img = read_rgb8(path).unwrap();
    let mut out = Vec::with_capacity(w * h * 3);
    for r in 0..h {
        for c in 0..w {
            let (sr, sc) = (r * img.height / h, c * img.width / w);
            let i = (sr * img.width + sc) * 3;
            out.extend_from_slice(&img.data[i..i + 3]);
        }
    }
    bevrt::bev::imageio::write_png_rgb8(path, w, h, &out).unwrap();
}

#[test]
fn camera_images_of_other_sizes_are_resized() {
    let dir = temp("sizes");
    let input = fixture_set(&dir);
    for stem in ["0000", "0001"] {
        resize_png(&input.join("front").join(format!("{stem}.png")), 482, 302); // half size
        resize_png(&input.join("rear").join(format!("{stem}.png")), 1928, 1208);
        // double
    }
    let out = dir.join("out");
    let report = run(&options(&input, &out, true)).unwrap();
    assert!(report.ok(), "{:?}", report.failed);
    for stem in ["0000", "0001"] {
        // Same aspect: the network sees (almost) the same nearest-resized classes.
        let a = agreement(
            &out.join("bev").join(format!("{stem}.png")),
            &fixtures().join("expected").join(format!("{stem}.png")),
        );
        assert!(a >= 0.97, "frame {stem}: agreement {a}");
    }
    // A label of the wrong size is named and its frame skipped.
    resize_png(&input.join("bev+occlusion").join("0001.png"), 482, 302);
    let out2 = dir.join("out2");
    let report = run(&options(&input, &out2, false)).unwrap();
    assert_eq!(report.frames, 1);
    assert_eq!(report.failed.len(), 1);
    let msg = &report.failed[0].message();
    assert!(
        msg.contains("bev+occlusion/0001.png") && msg.contains("482x302"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn existing_output_folder_needs_force() {
    let dir = temp("force");
    let input = fixtures().join("set");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), b"user data").unwrap();
    let err = run(&options(&input, &out, false)).unwrap_err().to_string();
    assert!(err.contains("--force") && err.contains("out"), "{err}");
    assert_eq!(files_in(&out), vec!["notes.txt"]);
    // Even the default-folder rule does not replace a folder with foreign files.
    let mut o = options(&input, &out, false);
    o.output.as_mut().unwrap().replace_own = true;
    assert!(run(&o).is_err());
    assert_eq!(files_in(&out), vec!["notes.txt"]);
    // --force writes into it and leaves the user's file alone.
    o.output.as_mut().unwrap().force = true;
    let report = run(&o).unwrap();
    assert_eq!(report.frames, 2);
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"user data");
    assert_eq!(files_in(&out.join("ipm")), vec!["0000.png", "0001.png"]);
    // An empty existing folder is fine without --force.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(run(&options(&input, &empty, false)).is_ok());
    // Our own earlier output is refused for an explicit --out ...
    assert!(run(&options(&input, &empty, false)).is_err());
    // ... and replaced for the default folder (run_bev twice in a row).
    let mut o = options(&input, &empty, false);
    o.output.as_mut().unwrap().replace_own = true;
    o.output.as_mut().unwrap().panels = false;
    let report = run(&o).unwrap();
    assert_eq!(report.frames, 2);
    assert!(
        !empty.join("panels").exists(),
        "old outputs are removed when the folder is replaced"
    );
    // The input folder is never an output folder.
    let err = run(&options(&input, &input.join("out"), false))
        .unwrap_err()
        .to_string();
    assert!(err.contains("input"), "{err}");
    assert!(!input.join("out").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

fn paint(path: &Path, rgb: [u8; 3], n: usize) {
    let mut img = read_rgb8(path).unwrap();
    for px in img.data.chunks_mut(3).take(n) {
        px.copy_from_slice(&rgb);
    }
    bevrt::bev::imageio::write_png_rgb8(path, img.width, img.height, &img.data).unwrap();
}

#[test]
fn unknown_colours_are_counted_and_warned_per_file() {
    let dir = temp("colours");
    let input = fixture_set(&dir);
    let cam = input.join("right").join("0000.png");
    let label = input.join("bev+occlusion").join("0001.png");
    paint(&cam, [255, 0, 255], 1000);
    // White: farther than the default tolerance from every BEV palette colour (a colour
    // near one, like (1, 2, 3) near black, is snapped to it instead).
    paint(&label, [255, 255, 255], 964 * 100); // the first 100 rows: rows 0..61 are cropped away
    let out = dir.join("out");
    let report: RunReport = run(&options(&input, &out, false)).unwrap();
    assert!(report.ok());
    let cam_w: Vec<&String> = report
        .warnings
        .iter()
        .filter(|w| w.contains(&cam.display().to_string()))
        .collect();
    assert_eq!(cam_w.len(), 1, "{:?}", report.warnings);
    assert!(cam_w[0].contains("1000 of 582256 pixels"), "{}", cam_w[0]);
    let lab_w: Vec<&String> = report
        .warnings
        .iter()
        .filter(|w| w.contains(&label.display().to_string()))
        .collect();
    assert_eq!(lab_w.len(), 1);
    assert!(lab_w[0].contains("96400 of"), "{}", lab_w[0]);
    // Unknown label cells are not scored: on the 64x128 grid, rows 61..100 of 482 cropped rows.
    let sc = report.scores.unwrap();
    let crop = bevrt::bev::CropResize::new(604, 964, 64, 128).unwrap();
    let unknown_rows = crop.src_rows.iter().filter(|&&r| r < 100).count();
    assert!(unknown_rows > 0);
    assert_eq!(sc.ipm.ignored, (unknown_rows * 128) as u64);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn numeric_stems_match_within_the_sync_tolerance() {
    let dir = temp("sync");
    let src = fixtures().join("set");
    let input = dir.join("set");
    // Timestamps: each camera a few ms off the front camera; frame 1 far off in `rear`.
    let offsets = [
        ("front", [1000, 1100]),
        ("rear", [1003, 1190]),
        ("left", [998, 1101]),
        ("right", [1004, 1096]),
    ];
    for (cam, ts) in offsets {
        std::fs::create_dir_all(input.join(cam)).unwrap();
        for (k, t) in ts.iter().enumerate() {
            std::fs::copy(
                src.join(cam).join(format!("000{k}.png")),
                input.join(cam).join(format!("{t}.png")),
            )
            .unwrap();
        }
    }
    let out = dir.join("out");
    let mut o = options(&input, &out, false);
    // Exact names match nothing.
    assert!(run(&o).is_err());
    o.sync_tolerance_ms = Some(5.0);
    let report = run(&o).unwrap();
    assert_eq!(report.frame_names, vec!["1000"]);
    assert_eq!(report.failed.len(), 1);
    assert!(
        report.failed[0].message().contains("1100") && report.failed[0].message().contains("rear"),
        "{:?}",
        report.failed
    );
    assert!(
        report.warnings.iter().any(|w| w.contains("rear/1190.png")),
        "{:?}",
        report.warnings
    );
    assert_eq!(files_in(&out.join("ipm")), vec!["1000.png"]);
    let _ = std::fs::remove_dir_all(&dir);
}

fn built_example() -> PathBuf {
    let status = std::process::Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet", "--example", "run_bev"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(
        status.success(),
        "cargo build --release --example run_bev failed"
    );
    // This test binary lives in <target>/release/deps/; the example in <target>/release/examples/
    // (so a CARGO_TARGET_DIR elsewhere works too).
    let exe = std::env::current_exe().unwrap();
    let release = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/release");
    release
        .join("examples")
        .join(format!("run_bev{}", std::env::consts::EXE_SUFFIX))
}

/// The README's first command: no arguments, shipped network, rig and sample set -> ./bev_out;
/// run twice in a row; then a damaged set through the binary for the exit status.
#[test]
fn binary_no_argument_default_and_exit_status() {
    let exe = built_example();
    let dir = temp("binary");
    for round in 0..2 {
        let o = std::process::Command::new(&exe)
            .current_dir(&dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "round {round}: {stdout}\n{stderr}");
        assert!(
            stdout.contains("frames/s") && stdout.contains("bev_out"),
            "{stdout}"
        );
        let bev = files_in(&dir.join("bev_out").join("bev"));
        assert!(!bev.is_empty());
        assert_eq!(bev, files_in(&dir.join("bev_out").join("panels")));
        assert!(dir.join("bev_out").join("metrics.json").is_file());
    }
    // --json, --ipm on a damaged copy: exit status 2, the bad file named on stderr.
    let input = fixture_set(&dir);
    let bad = input.join("left").join("0001.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\n truncated").unwrap();
    let o = std::process::Command::new(&exe)
        .current_dir(&dir)
        .args(["--ipm", "--size", "64x128", "--json", "--quiet", "--input"])
        .arg(&input)
        .args(["--out", "damaged"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(&bad.display().to_string()), "{stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let js: serde_json::Value =
        serde_json::from_str(stdout.trim().lines().last().unwrap()).unwrap();
    assert_eq!(js["frames"], 1);
    assert_eq!(js["failed"], 1);
    // An explicit --out that holds files is refused (exit 1) and left alone.
    let o = std::process::Command::new(&exe)
        .current_dir(&dir)
        .args(["--ipm", "--input"])
        .arg(&input)
        .args(["--out", "damaged"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A network whose cameras come in at twice its grid (tests/fixtures/golden/unetxst2x_tiny:
/// cameras 64x128, grid 32x64): the pipeline resizes the cameras to the input size, feeds the
/// homographies of the grid, and writes maps, panels and scores on the grid. Reference: the
/// same model run directly through a Session on inputs built here from the notes' crop/resize.
#[test]
fn cameras_larger_than_the_grid() {
    use bevrt::bev::geometry::CropResize;
    use bevrt::bev::{Palette, Rig};
    use bevrt::pipeline::network::BevNetwork;
    use bevrt::tensor::Tensor;
    use std::collections::HashMap;

    let model =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/golden/unetxst2x_tiny.onnx");
    let dir = temp("cameras2x");
    let input = fixtures().join("set");
    let out = dir.join("out");
    let mut o = options(&input, &out, true);
    o.model = Some(model.clone());
    let report = run(&o).unwrap();
    assert!(report.ok(), "{:?}", report.failed);
    assert_eq!(report.size, (32, 64));
    assert_eq!(report.input_size, (64, 128));
    let js: serde_json::Value = serde_json::from_str(&report.summary_json()).unwrap();
    assert_eq!(js["input_size"], serde_json::json!([64, 128]));

    let rig = Rig::load_default().unwrap();
    let pal = Palette::input_default().unwrap();
    let bev_pal = Palette::bev_default().unwrap();
    let mut s = bevrt::session::Session::load(&model).unwrap();
    for stem in ["0000", "0001"] {
        let mut feeds = HashMap::new();
        for cam in ["front", "rear", "left", "right"] {
            let img = read_rgb8(&input.join(cam).join(format!("{stem}.png"))).unwrap();
            let mut classes = Vec::new();
            pal.encode_classes(&img.data, &mut classes).unwrap();
            let grid = CropResize::new(img.height, img.width, 64, 128)
                .unwrap()
                .apply(&classes)
                .unwrap();
            let mut one_hot = vec![0f32; 10 * 64 * 128];
            for (i, &c) in grid.iter().enumerate() {
                if (c as usize) < 10 {
                    one_hot[c as usize * 64 * 128 + i] = 1.0;
                }
            }
            feeds.insert(
                cam.to_string(),
                Tensor::new(vec![1, 10, 64, 128], one_hot).unwrap(),
            );
        }
        let homs = BevNetwork::rig_homographies(&rig, (32, 64)).unwrap();
        feeds.insert(
            "homographies".to_string(),
            Tensor::new(vec![4, 3, 3], homs).unwrap(),
        );
        let logits = &s.run(&feeds).unwrap()["logits"];
        assert_eq!(logits.shape, vec![1, 10, 32, 64]);
        let mut want = Vec::new();
        bevrt::pipeline::run::argmax_into(&logits.data, 10, &mut Vec::new(), &mut want);
        let got = read_rgb8(&out.join("bev").join(format!("{stem}.png"))).unwrap();
        assert_eq!((got.width, got.height), (64, 32));
        let mut got_classes = Vec::new();
        bev_pal.encode_classes(&got.data, &mut got_classes).unwrap();
        assert_eq!(got_classes, want, "frame {stem}");
        let panel = read_rgb8(&out.join("panels").join(format!("{stem}.png"))).unwrap();
        let layout = bevrt::pipeline::panel::PanelLayout::new(32, 64);
        assert_eq!((panel.width, panel.height), (layout.width, layout.height));
    }
    let sc = report.scores.as_ref().expect("labels exist");
    let net = sc.network.as_ref().unwrap();
    assert_eq!(net.total() + net.ignored, 2 * 32 * 64);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Rewrites `png` as a JPEG of `quality` next to it (same stem) and removes the PNG.
fn to_jpeg(png: &Path, quality: u8) -> PathBuf {
    let img = read_rgb8(png).unwrap();
    let jpg = png.with_extension("jpg");
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode(
            &img.data,
            img.width as u32,
            img.height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
    std::fs::write(&jpg, bytes).unwrap();
    std::fs::remove_file(png).unwrap();
    jpg
}

/// Issue 18: frames as tools write them. A JPEG camera frame and a JPEG label are found by
/// discovery, their colours snapped to the palettes and counted (summary.json), and the maps
/// stay close to the PNG run's; `--strict-palette` gives those frames up, naming the files.
#[test]
fn jpeg_frames_snap_to_the_palette_and_strict_refuses_them() {
    let dir = temp("jpeg");
    let png_out = dir.join("png_out");
    let reference = run(&options(&fixtures().join("set"), &png_out, false)).unwrap();
    assert!(reference.ok());
    assert_eq!(reference.palette.snapped_camera_pixels, 0);
    let input = fixture_set(&dir);
    let cam = to_jpeg(&input.join("front").join("0000.png"), 90);
    let label = to_jpeg(&input.join("bev+occlusion").join("0001.png"), 90);
    let out = dir.join("out");
    let report = run(&options(&input, &out, false)).unwrap();
    assert!(report.ok(), "{:?}", report.failed);
    assert_eq!(report.frames, 2);
    let p = report.palette;
    assert!(
        p.snapped_camera_pixels > 0 && p.snapped_label_pixels > 0,
        "{p:?}"
    );
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("took the class of the nearest")),
        "{:?}",
        report.warnings
    );
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(
        v["palette"]["snapped_camera_pixels"].as_u64(),
        Some(p.snapped_camera_pixels)
    );
    assert_eq!(v["palette"]["strict"].as_bool(), Some(false));
    // The IPM maps of the JPEG frame against the PNG run: equal but for edge pixels.
    let share = agreement(&out.join("ipm/0000.png"), &png_out.join("ipm/0000.png"));
    assert!(share > 0.97, "{share}");
    assert!(
        read_rgb8(&out.join("ipm/0001.png")).unwrap()
            == read_rgb8(&png_out.join("ipm/0001.png")).unwrap()
    );
    // --strict-palette: both frames have a JPEG, both are given up naming it.
    let mut o = options(&input, &dir.join("strict"), false);
    o.strict_palette = true;
    let strict = run(&o).unwrap();
    assert_eq!(strict.frames, 0);
    let msgs: Vec<String> = strict.failed.iter().map(|f| f.message()).collect();
    assert_eq!(msgs.len(), 2, "{msgs:?}");
    for (m, f) in msgs.iter().zip([&cam, &label]) {
        assert!(
            m.contains(&f.display().to_string()) && m.contains("--strict-palette"),
            "{m}"
        );
    }
    // A stem with both a PNG and a JPEG is refused before anything is written.
    std::fs::copy(
        fixtures().join("set/front/0000.png"),
        input.join("front/0000.png"),
    )
    .unwrap();
    let e = run(&options(&input, &dir.join("both"), false))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("0000.jpg and 0000.png are both frame `0000`"),
        "{e}"
    );
    assert!(!dir.join("both").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
