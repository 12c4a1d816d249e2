//! evaluate: scores on the fixture split of tests/fixtures/run_bev against an independent
//! computation (onnxruntime's argmax in expected/, the labels cropped and resized here, the
//! IoU formula written out), the exact JSON shape, and bad data named by file; `--rgb` on a
//! generated photo split against segment-first-then-evaluate and the segmenter's own scores.

mod common;

use std::path::{Path, PathBuf};

use bevrt::bev::imageio::{read_rgb8, write_png_rgb8};
use bevrt::bev::palette::Palette;
use bevrt::pipeline::run::RgbOptions;
use bevrt::pipeline::segmenter::{default_class_map, default_segmenter, SegScratch, Segmenter};
use bevrt::pipeline::{evaluate, EvalOptions};
use common::rgb::{rgb_set, segmenter_scores};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/run_bev")
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt-evaluate-{name}-{}", std::process::id()));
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

fn opts(data: &Path) -> EvalOptions {
    let mut o = EvalOptions::new(data, &fixtures().join("warp_net.onnx"));
    o.threads = 2;
    o
}

/// BEV palette colour -> class, from the CSV (first column index, then r, g, b).
fn bev_classes() -> Vec<([u8; 3], u8, String)> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/palettes/cam2bev_bev_9_occl.csv"
    ))
    .unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                [
                    f[2].parse().unwrap(),
                    f[3].parse().unwrap(),
                    f[4].parse().unwrap(),
                ],
                f[0].parse().unwrap(),
                f[1].to_string(),
            )
        })
        .collect()
}

fn classes_of(path: &Path, pal: &[([u8; 3], u8, String)]) -> (usize, usize, Vec<u8>) {
    let img = read_rgb8(path).unwrap();
    let c = img
        .data
        .chunks(3)
        .map(|p| {
            pal.iter()
                .find(|(rgb, _, _)| rgb[..] == p[..])
                .map(|x| x.1)
                .unwrap_or(255)
        })
        .collect();
    (img.height, img.width, c)
}

/// The notes' label crop + nearest resize, 604x964 -> 64x128: rows 61..543, all columns.
fn label_on_grid(c: &[u8], hn: usize, wn: usize, h: usize, w: usize) -> Vec<u8> {
    let crop_h = wn * h / w; // 482
    let r0 = (hn - crop_h) / 2;
    let mut out = Vec::new();
    for i in 0..h {
        let r = r0 + ((2 * i + 1) * crop_h) / (2 * h);
        for j in 0..w {
            out.push(c[r * wn + ((2 * j + 1) * wn) / (2 * w)]);
        }
    }
    out
}

#[test]
fn scores_match_an_independent_computation() {
    let set = fixtures().join("set");
    let r = evaluate(&opts(&set)).unwrap();
    assert_eq!(r.frames(), 2);
    let pal = bev_classes();
    let mut counts = vec![[0u64; 3]; 10]; // tp, fp, fn per class
    for stem in ["0000", "0001"] {
        let (hn, wn, lab) =
            classes_of(&set.join("bev+occlusion").join(format!("{stem}.png")), &pal);
        let lab = label_on_grid(&lab, hn, wn, 64, 128);
        let (_, _, pred) = classes_of(
            &fixtures().join("expected").join(format!("{stem}.png")),
            &pal,
        );
        for (&p, &l) in pred.iter().zip(&lab) {
            if p == l {
                counts[p as usize][0] += 1;
            } else {
                counts[p as usize][1] += 1;
                counts[l as usize][2] += 1;
            }
        }
    }
    let js: serde_json::Value = serde_json::from_str(&r.json()).unwrap();
    assert_eq!(js["frames"], 2);
    let mut names: Vec<String> = Vec::new();
    for (_, i, n) in &pal {
        if *i as usize == names.len() {
            names.push(n.clone());
        }
    }
    let mut sum = 0.0;
    let mut defined = 0;
    for (c, name) in names.iter().enumerate() {
        let [tp, fp, fneg] = counts[c];
        let got = &js["network"]["iou"][name];
        if tp + fp + fneg == 0 {
            assert!(got.is_null(), "{name}: {got}");
            continue;
        }
        let want = 100.0 * tp as f64 / (tp + fp + fneg) as f64;
        sum += want;
        defined += 1;
        // The runtime and onnxruntime may split a few exact ties differently.
        assert!(
            (got.as_f64().unwrap() - want).abs() < 1.0,
            "{name}: {got} vs {want}"
        );
    }
    let miou = js["network"]["miou"].as_f64().unwrap();
    assert!((miou - sum / defined as f64).abs() < 1.0, "{miou}");
    assert!(js["ipm"]["miou"].as_f64().unwrap() > 0.0);
    assert!(js["ms_per_frame"].as_f64().unwrap() > 0.0);
    // The exact key order of the issue.
    let line = r.json();
    assert!(
        line.starts_with("{\"frames\": 2, \"network\": {\"miou\": "),
        "{line}"
    );
    assert!(line.contains("\"iou\": {\"road\": "), "{line}");
    let (n, i, m) = (
        line.find("\"network\"").unwrap(),
        line.find("\"ipm\"").unwrap(),
        line.find("\"ms_per_frame\"").unwrap(),
    );
    assert!(n < i && i < m);
    assert!(r.table().contains("mIoU"));
}

#[test]
fn bad_data_is_reported_by_file_name() {
    let dir = temp("bad");
    let src = fixtures().join("set");
    let fresh = |name: &str| {
        let d = dir.join(name);
        copy_dir(&src, &d);
        d
    };
    let err = |d: &Path| evaluate(&opts(d)).unwrap_err().to_string();

    let e = err(&dir.join("nowhere"));
    assert!(e.contains("nowhere"), "{e}");

    let d = fresh("no_left");
    std::fs::remove_dir_all(d.join("left")).unwrap();
    let e = err(&d);
    assert!(e.contains("left"), "{e}");

    let d = fresh("no_labels");
    std::fs::remove_dir_all(d.join("bev+occlusion")).unwrap();
    let e = err(&d);
    assert!(e.contains("bev+occlusion"), "{e}");

    let d = fresh("names");
    std::fs::rename(d.join("rear/0001.png"), d.join("rear/0007.png")).unwrap();
    let e = err(&d);
    assert!(e.contains("rear/0001.png"), "{e}");
    assert!(e.contains("0007"), "{e}");

    let d = fresh("label_names");
    std::fs::rename(
        d.join("bev+occlusion/0001.png"),
        d.join("bev+occlusion/0009.png"),
    )
    .unwrap();
    let e = err(&d);
    assert!(
        e.contains("0001") && e.contains("bev+occlusion/0009.png"),
        "{e}"
    );

    let d = fresh("label_size");
    let lab = d.join("bev+occlusion/0000.png");
    let img = read_rgb8(&lab).unwrap();
    bevrt::bev::imageio::write_png_rgb8(
        &lab,
        img.width,
        img.height - 4,
        &img.data[..img.width * (img.height - 4) * 3],
    )
    .unwrap();
    let e = err(&d);
    assert!(
        e.contains(&lab.display().to_string()) && e.contains("964x600"),
        "{e}"
    );

    let d = fresh("label_colours");
    let lab = d.join("bev+occlusion/0001.png");
    let mut img = read_rgb8(&lab).unwrap();
    // Magenta: farther than the default palette tolerance from every BEV colour (a colour
    // near one, like (9, 9, 9) near black, is snapped to it and counted instead).
    img.data[..30].copy_from_slice(&[255u8, 0, 255].repeat(10));
    bevrt::bev::imageio::write_png_rgb8(&lab, img.width, img.height, &img.data).unwrap();
    let e = err(&d);
    assert!(
        e.contains(&lab.display().to_string()) && e.contains("outside the BEV palette"),
        "{e}"
    );

    let d = fresh("corrupt");
    let cam = d.join("front/0000.png");
    std::fs::write(&cam, b"\x89PNG\r\n\x1a\nshort").unwrap();
    let e = err(&d);
    assert!(e.contains(&cam.display().to_string()), "{e}");

    // Camera colours outside the palette only warn: the evaluation still runs.
    let d = fresh("cam_colours");
    let cam = d.join("left/0001.png");
    let mut img = read_rgb8(&cam).unwrap();
    img.data[..300].copy_from_slice(&[255u8, 0, 255].repeat(100));
    bevrt::bev::imageio::write_png_rgb8(&cam, img.width, img.height, &img.data).unwrap();
    let r = evaluate(&opts(&d)).unwrap();
    assert!(r
        .run
        .warnings
        .iter()
        .any(|w| w.contains(&cam.display().to_string()) && w.contains("100 of")));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rgb_evaluation_is_segment_first_then_evaluate() {
    let root = temp("rgb");
    let set = rgb_set(&root);
    let palette = Palette::input_default().unwrap();
    let seg = Segmenter::load(&default_segmenter(), &default_class_map(), &palette).unwrap();
    let (acc, miou, images) = segmenter_scores(&seg, &set, &palette);
    assert_eq!(images, 8);

    // The reference: the same split with each camera image replaced by the segmenter's output
    // (palette colours), evaluated as an ordinary class-image split.
    let segmented = root.join("segmented");
    copy_dir(&set.join("bev+occlusion"), &segmented.join("bev+occlusion"));
    let (mut scratch, mut classes, mut rgb) = (SegScratch::default(), Vec::new(), Vec::new());
    for cam in ["front", "rear", "left", "right"] {
        std::fs::create_dir_all(segmented.join(cam)).unwrap();
        for name in ["000000.png", "000001.png"] {
            let img = read_rgb8(&set.join(format!("{cam}-rgb")).join(name)).unwrap();
            seg.segment(&img, &mut scratch, &mut classes).unwrap();
            palette.decode(&classes, &mut rgb);
            write_png_rgb8(&segmented.join(cam).join(name), img.width, img.height, &rgb).unwrap();
        }
    }
    drop(seg);
    let want = evaluate(&opts(&segmented)).unwrap();
    let mut o = opts(&set);
    o.rgb = Some(RgbOptions::default());
    let got = evaluate(&o).unwrap();
    assert_eq!(got.frames(), 2);
    let (g, w): (serde_json::Value, serde_json::Value) = (
        serde_json::from_str(&got.json()).unwrap(),
        serde_json::from_str(&want.json()).unwrap(),
    );
    assert_eq!(g["network"], w["network"]);
    assert_eq!(g["ipm"], w["ipm"]);
    assert!(w.get("segmenter").is_none());
    let s = &g["segmenter"];
    let close = |v: &serde_json::Value, x: f64| (v.as_f64().unwrap() - x).abs() < 1e-3;
    assert!(close(&s["miou"], miou), "{s} vs mIoU {miou}");
    assert!(close(&s["pixel_accuracy"], acc), "{s} vs accuracy {acc}");
    assert_eq!(s["iou"].as_object().unwrap().len(), 10, "{s}");
    assert!(got.table().contains("segmenter"), "{}", got.table());
    // From the class images themselves the network sees other inputs: another score.
    let exact = evaluate(&opts(&set)).unwrap();
    let e: serde_json::Value = serde_json::from_str(&exact.json()).unwrap();
    assert!(e.get("segmenter").is_none());
    assert_ne!(e["ipm"], g["ipm"]);

    // A split without photos (<camera>-rgb/) cannot be scored from photos: named.
    let mut o = opts(&fixtures().join("set"));
    o.rgb = Some(RgbOptions::default());
    let err = evaluate(&o).unwrap_err().to_string();
    assert!(
        err.contains("front-rgb") && err.contains("make_dataset --rgb"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&root);
}
