//! The IPM baseline against an independent per-cell reference, on camera images rendered
//! from a ground pattern through the shipped rig; set discovery and `run_set`.

use bevrt::bev::frames::discover;
use bevrt::bev::imageio::{read_rgb8, write_png_rgb8};
use bevrt::bev::ipm::{run_set, IpmBaseline, OutputGrid};
use bevrt::bev::palette::{Palette, UNKNOWN};
use bevrt::bev::{in_half_space, BevGrid, CameraModel, CropResize, Rig};
use glam::DVec3;
use std::path::{Path, PathBuf};

/// Ground pattern: 3 m tiles of classes 0..8.
fn pattern(x: f64, y: f64) -> u8 {
    ((x / 3.0).floor() as i64 + 2 * (y / 3.0).floor() as i64).rem_euclid(9) as u8
}

/// Renders one camera's class image (input classes; sky = 9 above the horizon) by casting
/// each pixel's ray onto the ground.
fn render(m: &CameraModel) -> Vec<u8> {
    let c = m.center();
    let mut out = vec![9u8; m.width * m.height];
    for v in 0..m.height {
        for u in 0..m.width {
            let r = m.pixel_ray(u as f64, v as f64);
            if r.z < 0.0 {
                let t = -c.z / r.z;
                out[v * m.width + u] = pattern(c.x + t * r.x, c.y + t * r.y);
            }
        }
    }
    out
}

struct Fixture {
    rig: Rig,
    grid: BevGrid,
    models: Vec<CameraModel>,
    images: Vec<Vec<u8>>,
    inp: Palette,
    bev: Palette,
}

fn fixture() -> Fixture {
    let rig = Rig::load(&Rig::default_dir()).unwrap();
    let grid = BevGrid::from_drone(&rig.drone);
    let models: Vec<CameraModel> = rig.cameras.iter().map(CameraModel::new).collect();
    let images = models.iter().map(render).collect();
    Fixture {
        rig,
        grid,
        models,
        images,
        inp: Palette::input_default().unwrap(),
        bev: Palette::bev_default().unwrap(),
    }
}

/// Reference: the baseline's definition evaluated per cell with CameraModel::project (the
/// 3D route, not the homography): last camera in paste order that sees the cell wins.
fn reference(f: &Fixture, u: f64, v: f64) -> Option<(usize, u8)> {
    let g = f.grid.pixel_to_ground(u, v);
    for (k, m) in f.models.iter().enumerate().rev() {
        if !in_half_space(m, &f.grid, u, v) {
            continue;
        }
        let Some(p) = m.project(DVec3::new(g.x, g.y, 0.0)) else {
            continue;
        };
        let (c, r) = ((p.x + 0.5).floor(), (p.y + 0.5).floor());
        if c >= 0.0 && r >= 0.0 && c < m.width as f64 && r < m.height as f64 {
            let cls = f.images[k][r as usize * m.width + c as usize];
            if cls != UNKNOWN {
                return Some((k, if cls == 9 { 7 } else { cls }));
            }
        }
    }
    None
}

fn run(f: &Fixture, og: OutputGrid, images: &[Vec<u8>]) -> Vec<u8> {
    let b = IpmBaseline::new(&f.rig, og, None, &f.inp, &f.bev).unwrap();
    let refs: Vec<&[u8]> = images.iter().map(Vec::as_slice).collect();
    let mut out = vec![0u8; b.cells()];
    b.run(&refs, &mut out).unwrap();
    out
}

#[test]
fn native_baseline_matches_reference_and_ground_truth() {
    let f = fixture();
    let og = OutputGrid::native(&f.grid);
    let out = run(&f, og, &f.images);
    let (mut covered, mut near, mut near_ok) = (0usize, 0usize, 0usize);
    for v in 0..f.grid.height {
        for u in 0..f.grid.width {
            let got = out[v * f.grid.width + u];
            let want = reference(&f, u as f64, v as f64);
            assert_eq!(got, want.map_or(9, |w| w.1), "cell ({u}, {v})");
            if let Some((_, cls)) = want {
                covered += 1;
                let g = f.grid.pixel_to_ground(u as f64, v as f64);
                if g.length() < 15.0 {
                    near += 1;
                    near_ok += (cls == pattern(g.x, g.y)) as usize;
                }
            }
        }
    }
    let cells = f.grid.height * f.grid.width;
    assert!(covered > cells * 9 / 10, "covered {covered} of {cells}");
    // Within 15 m the baseline reproduces the ground pattern (nearest sampling only errs at tile edges).
    assert!(near_ok as f64 > 0.97 * near as f64, "{near_ok} of {near}");
    // Under the vehicle no camera sees the ground: occluded.
    let c = f.grid.ground_to_pixel(0.5, 0.1);
    assert_eq!(
        out[c.y.round() as usize * f.grid.width + c.x.round() as usize],
        9
    );
}

#[test]
fn network_grid_samples_cell_centres_of_the_cropped_grid() {
    let f = fixture();
    let (h, w) = (128, 256);
    let og = OutputGrid::network(&f.grid, h, w).unwrap();
    let out = run(&f, og.clone(), &f.images);
    for j in 0..h {
        for i in 0..w {
            // Hand-written cell centre: crop 482 rows from row 61, 964/256 and 482/128 native px per cell.
            let (u, v) = (
                (i as f64 + 0.5) * 964.0 / 256.0 - 0.5,
                61.0 + (j as f64 + 0.5) * 482.0 / 128.0 - 0.5,
            );
            let (ou, ov) = og.native_point(i, j);
            assert!((ou - u).abs() < 1e-9 && (ov - v).abs() < 1e-9);
            assert_eq!(
                out[j * w + i],
                reference(&f, u, v).map_or(9, |x| x.1),
                "cell ({i}, {j})"
            );
        }
    }
    // Nearly the same as resizing the native baseline like a label (differences only where a
    // native pixel's centre and the network cell centre sample different camera pixels).
    let native = run(&f, OutputGrid::native(&f.grid), &f.images);
    let resized = CropResize::new(604, 964, h, w)
        .unwrap()
        .apply(&native)
        .unwrap();
    let same = resized.iter().zip(&out).filter(|(a, b)| a == b).count();
    assert!(same as f64 > 0.97 * (h * w) as f64, "{same} of {}", h * w);
}

#[test]
fn coverage_is_explicit_black_obstacles_are_kept() {
    let f = fixture();
    let og = OutputGrid::native(&f.grid);
    let pattern_out = run(&f, og.clone(), &f.images);
    let black: Vec<Vec<u8>> = f.images.iter().map(|im| vec![7u8; im.len()]).collect();
    let out = run(&f, og.clone(), &black);
    for (a, b) in pattern_out.iter().zip(&out) {
        // Same coverage; covered cells are obstacle (7), uncovered occluded (9).
        assert_eq!(*b, if *a == 9 { 9 } else { 7 });
    }
    // Unknown colours cover nothing.
    let unknown: Vec<Vec<u8>> = f.images.iter().map(|im| vec![UNKNOWN; im.len()]).collect();
    assert!(run(&f, og, &unknown).iter().all(|&c| c == 9));
}

#[test]
fn paste_order_front_rear_left_right() {
    let f = fixture();
    let og = OutputGrid::native(&f.grid);
    // Each camera sees one class: front road 0, rear sidewalk 1, left car 3, right truck 4.
    let flat: Vec<Vec<u8>> = f
        .images
        .iter()
        .zip([0u8, 1, 3, 4])
        .map(|(im, c)| vec![c; im.len()])
        .collect();
    let out = run(&f, og, &flat);
    let at = |x: f64, y: f64| {
        let p = f.grid.ground_to_pixel(x, y);
        out[p.y.round() as usize * f.grid.width + p.x.round() as usize]
    };
    assert_eq!(at(10.0, 0.2), 0); // front only
    assert_eq!(at(-10.0, 0.2), 1); // rear only
    assert_eq!(at(10.0, 9.0), 3); // front and left: left pasted later
    assert_eq!(at(-8.0, -9.0), 4); // rear and right: right pasted later
    assert_eq!(at(0.2, 10.0), 3);
}

#[test]
fn wrong_input_sizes_are_errors_naming_the_camera() {
    let f = fixture();
    let b = IpmBaseline::new(&f.rig, OutputGrid::native(&f.grid), None, &f.inp, &f.bev).unwrap();
    let mut imgs: Vec<&[u8]> = f.images.iter().map(Vec::as_slice).collect();
    let short = vec![0u8; 10];
    imgs[2] = &short;
    let e = b
        .run(&imgs, &mut vec![0; b.cells()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("left"), "{e}");
}

#[test]
fn resized_camera_inputs_sample_the_same_scene() {
    // Half-size camera images (302 x 482) of the same scene give nearly the same BEV.
    let f = fixture();
    let og = OutputGrid::native(&f.grid);
    let full = run(&f, og.clone(), &f.images);
    let half: Vec<Vec<u8>> = f
        .images
        .iter()
        .map(|im| {
            (0..302 * 482)
                .map(|k| im[(k / 482 * 2) * 964 + (k % 482) * 2])
                .collect()
        })
        .collect();
    let b = IpmBaseline::new(&f.rig, og, Some(&[(302, 482); 4]), &f.inp, &f.bev).unwrap();
    let refs: Vec<&[u8]> = half.iter().map(Vec::as_slice).collect();
    let mut out = vec![0u8; b.cells()];
    b.run(&refs, &mut out).unwrap();
    // Within 12 m, where a camera pixel is small against the 3 m tiles.
    let (mut n, mut same) = (0usize, 0usize);
    for (k, (a, b)) in full.iter().zip(&out).enumerate() {
        if f.grid
            .pixel_to_ground((k % 964) as f64, (k / 964) as f64)
            .length()
            < 12.0
        {
            n += 1;
            same += (a == b) as usize;
        }
    }
    assert!(same as f64 > 0.95 * n as f64, "{same} of {n}");
}

// ---- set discovery and run_set ----

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt_ipm_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn touch_png(path: &Path) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_png_rgb8(path, 2, 1, &[0, 0, 0, 128, 64, 128]).unwrap();
}

const CAMS: [&str; 4] = ["front", "rear", "left", "right"];

#[test]
fn discover_matches_by_stem_and_names_missing_frames() {
    let d = temp_dir("disc");
    for cam in CAMS {
        for n in ["b", "a", "c"] {
            if !(cam == "left" && n == "b") {
                touch_png(&d.join(cam).join(format!("{n}.png")));
            }
        }
    }
    touch_png(&d.join("bev+occlusion/a.png"));
    let set = discover(&d, &CAMS, None).unwrap();
    let names: Vec<&str> = set.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["a", "c"]);
    assert_eq!(set.frames[0].camera_paths[2], d.join("left/a.png"));
    assert_eq!(set.frames[0].label, Some(d.join("bev+occlusion/a.png")));
    assert_eq!(set.frames[1].label, None);
    assert!(
        set.problems.iter().any(|p| p.contains("left/b.png")),
        "{:?}",
        set.problems
    );
    assert!(
        set.problems
            .iter()
            .any(|p| p.contains("bev+occlusion/c.png")),
        "{:?}",
        set.problems
    );
    std::fs::remove_dir_all(d.join("rear")).unwrap();
    let e = discover(&d, &CAMS, None).unwrap_err().to_string();
    assert!(e.contains("rear"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn discover_with_sync_tolerance() {
    let d = temp_dir("sync");
    let stamps: [&[u64]; 4] = [
        &[1000, 1100, 1200, 1300],
        &[1004, 1098, 1260, 1301],
        &[998, 1103, 1199, 1302],
        &[1001, 1100, 1205, 1500],
    ];
    for (cam, ts) in CAMS.iter().zip(stamps) {
        for t in ts {
            touch_png(&d.join(cam).join(format!("{t}.png")));
        }
    }
    let set = discover(&d, &CAMS, Some(10.0)).unwrap();
    let names: Vec<&str> = set.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["1000", "1100"]); // 1200: rear 1260 too far; 1300: right 1500 too far
    assert_eq!(set.frames[0].camera_paths[1], d.join("rear/1004.png"));
    assert_eq!(set.frames[1].camera_paths[2], d.join("left/1103.png"));
    assert!(
        set.problems
            .iter()
            .any(|p| p.contains("1200") && p.contains("rear/")),
        "{:?}",
        set.problems
    );
    assert!(
        set.problems.iter().any(|p| p.contains("right/1500.png")),
        "{:?}",
        set.problems
    );
    // Exact matching finds no common name at all.
    assert!(discover(&d, &CAMS, None).is_err());
    touch_png(&d.join("front/abc.png"));
    let e = discover(&d, &CAMS, Some(10.0)).unwrap_err().to_string();
    assert!(e.contains("abc.png"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn run_set_writes_bev_pngs_and_guards_the_output() {
    let f = fixture();
    let d = temp_dir("set");
    let input = d.join("set");
    for (k, cam) in CAMS.iter().enumerate() {
        let mut rgb = Vec::new();
        f.inp.decode(&f.images[k], &mut rgb);
        for n in ["f0", "f1"] {
            std::fs::create_dir_all(input.join(cam)).unwrap();
            write_png_rgb8(&input.join(cam).join(format!("{n}.png")), 964, 604, &rgb).unwrap();
        }
    }
    // f1's rear image is corrupt: named, skipped, f0 still written.
    std::fs::write(input.join("rear/f1.png"), b"\x89PNG\r\n\x1a\nbroken").unwrap();
    let out = d.join("out");
    let rep = run_set(&f.rig, &input, &out, Some((128, 256)), false, None, false).unwrap();
    assert_eq!(rep.written, vec![out.join("f0.png")]);
    assert_eq!(rep.failed_frames, 1);
    assert!(
        rep.problems.iter().any(|p| p.contains("rear/f1.png")),
        "{:?}",
        rep.problems
    );
    let img = read_rgb8(&out.join("f0.png")).unwrap();
    assert_eq!((img.width, img.height), (256, 128));
    let mut classes = Vec::new();
    assert_eq!(f.bev.encode_classes(&img.data, &mut classes).unwrap(), 0);
    assert_eq!(
        classes,
        run(
            &f,
            OutputGrid::network(&f.grid, 128, 256).unwrap(),
            &f.images
        )
    );
    // A non-empty output folder is refused without force; the input is never an output.
    let e = run_set(&f.rig, &input, &out, None, false, None, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--force"), "{e}");
    // The GPU backend writes the same files.
    let rep = run_set(&f.rig, &input, &out, Some((128, 256)), true, None, true).unwrap();
    assert_eq!(rep.written, vec![out.join("f0.png")]);
    assert_eq!(read_rgb8(&out.join("f0.png")).unwrap(), img);
    assert!(run_set(
        &f.rig,
        &input,
        &input.join("front"),
        None,
        true,
        None,
        false
    )
    .is_err());
    assert!(!out.read_dir().unwrap().any(|e| e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains(".tmp")));
    std::fs::remove_dir_all(&d).unwrap();
}

// ---- GPU baseline ----

#[test]
fn gpu_baseline_equals_cpu_twin_cell_for_cell() {
    use bevrt::bev::ipm_gpu::GpuIpmBaseline;
    let ctx = bevrt::internals::gpu::Context::shared()
        .expect("a GPU adapter (lavapipe: apt-get install -y mesa-vulkan-drivers)");
    let f = fixture();
    // Scene images plus damage: an unknown-colour block and a black obstacle block per camera.
    let mut images = f.images.clone();
    for (k, im) in images.iter_mut().enumerate() {
        for r in 400..460 {
            for c in (100 + 150 * k)..(220 + 150 * k) {
                im[r * 964 + c] = UNKNOWN;
                im[r * 964 + c + 300] = 7;
            }
        }
    }
    let refs: Vec<&[u8]> = images.iter().map(Vec::as_slice).collect();
    for og in [
        OutputGrid::native(&f.grid),
        OutputGrid::network(&f.grid, 256, 512).unwrap(),
        OutputGrid::network(&f.grid, 64, 128).unwrap(),
    ] {
        let cpu = IpmBaseline::new(&f.rig, og.clone(), None, &f.inp, &f.bev).unwrap();
        let mut want = vec![0u8; cpu.cells()];
        cpu.run(&refs, &mut want).unwrap();
        let mut gpu = GpuIpmBaseline::new(ctx.clone(), cpu).unwrap();
        let mut got = vec![0u8; want.len()];
        gpu.run(&refs, &mut got).unwrap();
        let diff: Vec<usize> = (0..want.len()).filter(|&i| got[i] != want[i]).collect();
        assert!(
            diff.is_empty(),
            "{}x{}: {} cells differ, first {:?}",
            og.h,
            og.w,
            diff.len(),
            &diff[..diff.len().min(5)]
        );
        // Several classes present, occluded included, so the comparison is not vacuous.
        let present = (0..10u8).filter(|c| want.contains(c)).count();
        assert!(present >= 8, "{present} classes");
        // A second frame through the same prepared dispatches: flat classes.
        let flat: Vec<Vec<u8>> = (0..4).map(|k| vec![[0u8, 1, 3, 4][k]; 964 * 604]).collect();
        let frefs: Vec<&[u8]> = flat.iter().map(Vec::as_slice).collect();
        gpu.run(&frefs, &mut got).unwrap();
        gpu.baseline().run(&frefs, &mut want).unwrap();
        assert_eq!(got, want);
    }
}
