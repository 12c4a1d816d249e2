//! run_bev --rgb: the segmenter front end (bevrt::pipeline::segmenter) and the pipeline run on
//! a tiny synthetic RGB set (bevrt::synth, `rgb: true`).
//!
//! References: the generator's class images of the same frames (the segmentation must agree
//! with them on most pixels: measured 97 % pixel accuracy here with the 256x512 segmenter, 96 %
//! with weights/segformer_tiny.onnx, asserted > 90 %), PIL's bilinear
//! resize weights (analytic triangle filter), the class-map file format.

mod common;

use std::path::{Path, PathBuf};

use bevrt::bev::imageio::read_rgb8;
use bevrt::bev::palette::Palette;
use bevrt::pipeline::panel::PanelLayout;
use bevrt::pipeline::run::RgbOptions;
use bevrt::pipeline::segmenter::{default_class_map, default_segmenter, ClassMap, Segmenter, Taps};
use bevrt::pipeline::{run, Log, OutputOptions, RunOptions};
use common::rgb::{rgb_set, segmenter_scores};

/// A fresh, empty temporary folder for one test.
fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt-run_bev_rgb-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn rgb_run_writes_bev_and_segmentation_agrees_with_class_images() {
    let root = temp("run");
    let set = rgb_set(&root);
    let palette = Palette::input_default().unwrap();

    let seg = Segmenter::load(&default_segmenter(), &default_class_map(), &palette).unwrap();
    assert_eq!(seg.input_size, (256, 512));
    assert_eq!(seg.classes, 10);
    let (acc, miou, images) = segmenter_scores(&seg, &set, &palette);
    eprintln!("segmenter on {images} camera images: pixel accuracy {acc:.2} %, mIoU {miou:.2} %");
    assert_eq!(images, 8);
    assert!(acc > 90.0, "segmenter pixel accuracy {acc:.2} %");

    // Optional: the same measurement on a bigger set (docs/run_bev.md's figures).
    if let Ok(dir) = std::env::var("BEVRT_RGB_MEASURE") {
        let (acc, miou, images) = segmenter_scores(&seg, Path::new(&dir), &palette);
        eprintln!("{dir}: {images} camera images: pixel accuracy {acc:.2} %, mIoU {miou:.2} %");
    }
    drop(seg);

    let out = root.join("out");
    let mut o = RunOptions::new(&set);
    o.threads = 2;
    o.log = Log::Off;
    o.rgb = Some(RgbOptions::default());
    o.output = Some(OutputOptions {
        dir: out.clone(),
        force: false,
        replace_own: false,
        panels: true,
    });
    let report = run(&o).unwrap();
    assert!(report.ok(), "{:?}", report.failed);
    assert_eq!(report.frames, 2);
    let layout = PanelLayout::with_rgb_row(report.size.0, report.size.1);
    for name in ["000000", "000001"] {
        let bev = read_rgb8(&out.join("bev").join(format!("{name}.png"))).unwrap();
        assert_eq!((bev.height, bev.width), report.size);
        let panel = read_rgb8(&out.join("panels").join(format!("{name}.png"))).unwrap();
        assert_eq!((panel.width, panel.height), (layout.width, layout.height));
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let used = summary["segmenter"]["model"].as_str().unwrap();
    assert!(used.ends_with("segformer_skip_256x512.onnx"), "{used}");
    assert_eq!(summary["summary"]["frames"], 2);
    let sc = report.scores.as_ref().expect("the set has labels");
    assert_eq!(sc.frames, 2);
    let net = sc.network.as_ref().unwrap().miou();
    eprintln!("BEV mIoU from the segmenter's output: {net:.2} %");
    // The network on the segmentation does clearly better than chance over 10 classes.
    assert!(net > 15.0, "BEV mIoU {net:.2} %");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bad_class_map_and_bad_segmenter_are_named_errors() {
    let root = temp("bad");
    let set = rgb_set(&root);
    // Line 7 (after 5 comment lines and a good row) has an unknown input class.
    let bad = root.join("bad_map.csv");
    let mut text = std::fs::read_to_string(default_class_map()).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    let header = rows.iter().take_while(|l| l.starts_with('#')).count();
    let mut lines: Vec<String> = rows.iter().map(|s| s.to_string()).collect();
    lines[header + 1] = "1,sidewalk,12,sidewalk".into();
    text = lines.join("\n");
    std::fs::write(&bad, &text).unwrap();
    let bad_line = header + 2;

    let mut o = RunOptions::new(&set);
    o.threads = 1;
    o.rgb = Some(RgbOptions {
        camera_input: None,
        segmenter: default_segmenter(),
        class_map: bad.clone(),
    });
    let e = run(&o).unwrap_err().to_string();
    assert!(e.contains("bad_map.csv"), "{e}");
    assert!(e.contains(&format!("line {bad_line}")), "{e}");
    assert!(e.contains("input_index 12"), "{e}");

    // Parse errors: wrong field count, duplicate and missing classes.
    let palette = Palette::input_default().unwrap();
    let f = Path::new("map.csv");
    let e = ClassMap::parse("# c\n0,road,0\n", f, &palette)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("map.csv") && e.contains("line 2") && e.contains("4 fields"),
        "{e}"
    );
    let e = ClassMap::parse("0,road,0,road\n0,road,0,road\n", f, &palette)
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 2") && e.contains("twice"), "{e}");
    let e = ClassMap::parse("0,road,0,road\n2,person,2,person\n", f, &palette)
        .unwrap_err()
        .to_string();
    assert!(e.contains("segmenter class 1"), "{e}");
    let e = ClassMap::parse("0,road,0,car\n", f, &palette)
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 1") && e.contains("`car`"), "{e}");
    // The shipped Cityscapes map parses: 19 classes, road -> road, sky -> sky.
    let cs = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("palettes/cityscapes19_to_10.csv");
    let m = ClassMap::load(&cs, &palette).unwrap();
    assert_eq!(m.map.len(), 19);
    assert_eq!((m.map[0], m.map[10]), (0, 9));

    // A model with another interface (the BEV network: five inputs) names the model and inputs.
    let bev = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("weights/bev_unetxst.onnx");
    o.rgb = Some(RgbOptions {
        camera_input: None,
        segmenter: bev,
        class_map: default_class_map(),
    });
    let e = run(&o)
        .expect_err("a BEV network is no segmenter")
        .to_string();
    assert!(
        e.contains("bev_unetxst.onnx") && e.contains("inputs") && e.contains("front"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn bilinear_taps_match_pil_triangle_filter() {
    // Shrinking 4 -> 2 (PIL BILINEAR, support 2): output 0 at centre 1.0 reads inputs 0..2 with
    // triangle weights 0.75, 0.75, 0.25 (normalised /1.75).
    let t = Taps::bilinear(4, 2);
    assert_eq!((t.start[0], t.len[0]), (0, 3));
    let w = &t.w[..3];
    for (g, e) in w.iter().zip([0.75f32 / 1.75, 0.75 / 1.75, 0.25 / 1.75]) {
        assert!((g - e).abs() < 1e-6, "{w:?}");
    }
    // Enlarging 2 -> 8: plain half-pixel bilinear (PyTorch align_corners=False), clamped:
    // output 0 -> input 0; output 3 at source 0.375 -> 0.625·in0 + 0.375·in1.
    let t = Taps::bilinear(2, 8);
    assert_eq!((t.start[0], t.len[0], t.w[0]), (0, 1, 1.0));
    let m = t.max;
    assert_eq!(t.start[3], 0);
    assert!((t.w[3 * m] - 0.625).abs() < 1e-6 && (t.w[3 * m + 1] - 0.375).abs() < 1e-6);
    assert_eq!((t.start[7], t.len[7]), (1, 1));
}

/// Builds an example binary (as tests/run_bev.rs does) and returns its path: the test binary
/// lives in <target>/release/deps/, the examples in <target>/release/examples/.
fn built_example(name: &str) -> PathBuf {
    let status = std::process::Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet", "--example", name])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .unwrap();
    assert!(status.success(), "cargo build --release --example {name}");
    let exe = std::env::current_exe().unwrap();
    let release = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/release");
    release
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX))
}

/// The model a `run_bev` command line used, from its summary.json.
fn run_bev_model(exe: &Path, args: &[&str], out: &Path) -> String {
    let o = std::process::Command::new(exe)
        .args(args)
        .args(["--no-panels", "--quiet", "--threads", "2", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "run_bev {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    summary["model"].as_str().unwrap().to_string()
}

/// Photos (`--rgb`) default to weights/bev_unetxst_rgb.onnx, class images keep
/// weights/bev_unetxst.onnx, and an explicit --model wins over both (issue 20: two files).
#[test]
fn rgb_command_lines_default_to_the_photo_network() {
    use bevrt::pipeline::{choose_model, default_model, default_rgb_model};

    let other = Path::new("/elsewhere/net.onnx");
    assert_eq!(choose_model(None, false), default_model());
    assert_eq!(choose_model(None, true), default_rgb_model());
    assert_eq!(choose_model(Some(other), true), other);
    assert_eq!(choose_model(Some(other), false), other);
    assert!(default_rgb_model().ends_with("weights/bev_unetxst_rgb.onnx"));

    // The photo network is its own weights (not a copy) with the class-image network's
    // interface, as its metadata says.
    let (class_net, photo_net) = (default_model(), default_rgb_model());
    assert_ne!(
        std::fs::read(&class_net).unwrap(),
        std::fs::read(&photo_net).unwrap(),
        "{} is a copy of {}",
        photo_net.display(),
        class_net.display()
    );
    let meta = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p.with_extension("json")).unwrap()).unwrap()
    };
    let (mc, mp) = (meta(&class_net), meta(&photo_net));
    for k in ["inputs", "outputs", "input_classes", "output_classes"] {
        assert_eq!(mc[k], mp[k], "{k}");
    }

    // Through the binaries: the summary names the network that ran.
    let root = temp("default_model");
    let set = rgb_set(&root);
    let set_arg = set.to_str().unwrap();
    let exe = built_example("run_bev");
    let used = run_bev_model(&exe, &["--rgb", "--input", set_arg], &root.join("a"));
    assert!(used.ends_with("bev_unetxst_rgb.onnx"), "{used}");
    let class_arg = class_net.to_str().unwrap();
    let used = run_bev_model(
        &exe,
        &["--rgb", "--input", set_arg, "--model", class_arg],
        &root.join("b"),
    );
    assert!(used.ends_with("weights/bev_unetxst.onnx"), "{used}");
    let used = run_bev_model(&exe, &["--input", set_arg], &root.join("c"));
    assert!(used.ends_with("weights/bev_unetxst.onnx"), "{used}");

    // evaluate --rgb names its network on the line after the table, and scores the photo
    // network from the photos clearly above chance.
    let exe = built_example("evaluate");
    let o = std::process::Command::new(&exe)
        .args([
            "--data",
            set_arg,
            "--rgb",
            "--json",
            "--quiet",
            "--threads",
            "2",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("bev_unetxst_rgb.onnx"), "{stdout}");
    let last: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let miou = last["network"]["miou"].as_f64().unwrap();
    eprintln!("evaluate --rgb, photo network, 2 frames: BEV mIoU {miou:.2} %");
    assert!(miou > 15.0, "BEV mIoU {miou:.2} %");
    let _ = std::fs::remove_dir_all(&root);
}
