//! Dataset generator: palette exactness, determinism, layout, split rules, bad input,
//! occlusion against a brute-force reference, and class coverage.
//!
//! cargo test --release --test synth

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use bevrt::bev::geometry::{BevGrid, CameraModel};
use bevrt::bev::rig::Rig;
use bevrt::synth::classes::{cam, BEV_COLORS};
use bevrt::synth::dataset::{parse_split, split_counts, DatasetOptions, LABEL_DIR};
use bevrt::synth::scene::EGO;
use bevrt::synth::{
    generate_frame, write_dataset, Class, Ground, Lighting, Object, Rect, Renderer, Scene,
};
use glam::{DVec2, DVec3};
use rayon::prelude::*;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// (class index, class name, colour) rows of a palette CSV, in file order.
fn palette(name: &str) -> Vec<(usize, String, [u8; 3])> {
    let text = std::fs::read_to_string(root().join("palettes").join(name)).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].to_string(),
                [
                    f[2].parse().unwrap(),
                    f[3].parse().unwrap(),
                    f[4].parse().unwrap(),
                ],
            )
        })
        .collect()
}

fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt_synth_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn class_colours_match_the_palette_files() {
    let bev = palette("cam2bev_bev_9_occl.csv");
    for c in Class::ALL {
        let first = bev.iter().find(|r| r.0 == c.index()).unwrap();
        assert_eq!(first.1, c.name(), "class {} name", c.index());
        assert_eq!(first.2, BEV_COLORS[c.index()], "class {} colour", c.name());
    }
    let input = palette("cam2bev_input_10.csv");
    for (color, class) in cam::ALL {
        assert!(
            input.iter().any(|r| r.2 == color && r.1 == class),
            "{color:?} is not a `{class}` colour of the input palette"
        );
    }
}

#[test]
fn every_pixel_has_an_exact_palette_colour() {
    let rig = Rig::load_default().unwrap();
    let input: HashSet<[u8; 3]> = palette("cam2bev_input_10.csv")
        .into_iter()
        .map(|r| r.2)
        .collect();
    let bev: HashSet<[u8; 3]> = palette("cam2bev_bev_9_occl.csv")
        .into_iter()
        .map(|r| r.2)
        .collect();
    for index in 0..2 {
        let f = generate_frame(&rig, 11, index).unwrap();
        assert_eq!(f.cameras.len(), 4);
        for (img, c) in f.cameras.iter().zip(&rig.cameras) {
            assert_eq!(
                (img.width() as f64, img.height() as f64),
                (2.0 * c.px, 2.0 * c.py)
            );
            let mut seen = HashSet::new();
            for p in img.pixels() {
                seen.insert(p.0);
            }
            for s in &seen {
                assert!(
                    input.contains(s),
                    "camera {} pixel colour {s:?} is not in the input palette",
                    c.name
                );
            }
            assert!(
                seen.len() >= 4,
                "camera {} shows only {} colours",
                c.name,
                seen.len()
            );
        }
        assert_eq!((f.bev.width(), f.bev.height()), (964, 604));
        for p in f.bev.pixels() {
            assert!(
                bev.contains(&p.0),
                "label colour {:?} is not in the BEV palette",
                p.0
            );
        }
    }
}

#[test]
fn frames_are_identical_whatever_the_thread_count() {
    let rig = Rig::load_default().unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let a = one.install(|| generate_frame(&rig, 5, 17).unwrap());
    let b = three.install(|| generate_frame(&rig, 5, 17).unwrap());
    assert!(a == b, "frame differs between 1 and 3 threads");
    let c = generate_frame(&rig, 5, 18).unwrap();
    assert!(a.bev != c.bev, "frames 17 and 18 have the same label");
    let d = generate_frame(&rig, 6, 17).unwrap();
    assert!(a.bev != d.bev, "seeds 5 and 6 give the same label");
}

/// Every file under `dir`, relative path -> bytes.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn dataset_layout_split_and_determinism() {
    let rig = Rig::load_default().unwrap();
    let renderer = Renderer::new(&rig).unwrap();
    let out_a = tmp_dir("layout_a");
    let out_b = tmp_dir("layout_b");
    let opts = |out: &Path| DatasetOptions {
        out: out.to_path_buf(),
        frames: 5,
        seed: 42,
        split: [0.6, 0.2, 0.2],
        force: false,
        rgb: false,
    };
    let calls = std::sync::atomic::AtomicU64::new(0);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let sa = one
        .install(|| {
            write_dataset(&renderer, &opts(&out_a), || {
                calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
        })
        .unwrap();
    let sb = two
        .install(|| write_dataset(&renderer, &opts(&out_b), || {}))
        .unwrap();
    assert_eq!(calls.into_inner(), 5);
    assert_eq!(sa.counts, [3, 1, 1]);
    assert_eq!(sa, sb);
    assert_eq!(sa.class_pixels.iter().sum::<u64>(), 5 * 964 * 604);
    let ta = tree(&out_a);
    let tb = tree(&out_b);
    assert!(ta == tb, "datasets written with 1 and 2 threads differ");
    let mut expected = Vec::new();
    for (split, names) in [("train", 0..3), ("val", 3..4), ("test", 4..5)] {
        for folder in ["front", "rear", "left", "right", LABEL_DIR] {
            for i in names.clone() {
                expected.push(format!("{split}/{folder}/{i:06}.png"));
            }
        }
    }
    expected.sort();
    let got: Vec<String> = ta.keys().cloned().collect();
    assert_eq!(got, expected);
    // Files are RGB8 PNGs of the rig's sizes.
    for (name, bytes) in &ta {
        let img = image::load_from_memory(bytes).unwrap();
        assert_eq!(img.color(), image::ColorType::Rgb8, "{name}");
        assert_eq!((img.width(), img.height()), (964, 604), "{name}");
    }
    // The label file holds the frame that generate_frame makes.
    let f = generate_frame(&rig, 42, 3).unwrap();
    let label = image::load_from_memory(&ta["val/bev+occlusion/000003.png"])
        .unwrap()
        .to_rgb8();
    assert!(label == f.bev);
    let front = image::load_from_memory(&ta["val/front/000003.png"])
        .unwrap()
        .to_rgb8();
    assert!(front == f.cameras[0]);

    // A non-empty folder is refused without --force and replaced with it.
    let err = write_dataset(&renderer, &opts(&out_a), || {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("not empty") && err.contains("--force"),
        "{err}"
    );
    let stray = out_a.join("README.txt");
    std::fs::write(&stray, "user file").unwrap();
    let all_test = DatasetOptions {
        frames: 2,
        split: [0.0, 0.0, 1.0],
        force: true,
        rgb: true,
        ..opts(&out_a)
    };
    let s = write_dataset(&renderer, &all_test, || {}).unwrap();
    assert_eq!(s.counts, [0, 0, 2]);
    let t = tree(&out_a);
    assert_eq!(t.len(), 19, "{:?}", t.keys().collect::<Vec<_>>());
    for cam in ["front", "rear", "left", "right"] {
        let rgb = image::load_from_memory(&t[&format!("test/{cam}-rgb/000001.png")]).unwrap();
        assert_eq!((rgb.width(), rgb.height()), (964, 604));
        // The class images do not change when RGB renders are asked for.
        assert!(t[&format!("test/{cam}/000001.png")] == ta[&format!("train/{cam}/000001.png")]);
    }
    assert!(t.contains_key("README.txt") && t.contains_key("test/bev+occlusion/000001.png"));
    assert!(!out_a.join("train").exists() && !out_a.join("val").exists());
    let _ = std::fs::remove_dir_all(&out_a);
    let _ = std::fs::remove_dir_all(&out_b);
}

#[test]
fn split_counts_add_up_and_bad_arguments_are_refused() {
    assert_eq!(split_counts(10, [0.8, 0.1, 0.1]), [8, 1, 1]);
    assert_eq!(split_counts(1000, [0.8, 0.1, 0.1]), [800, 100, 100]);
    assert_eq!(split_counts(7, [1.0, 1.0, 1.0]), [2, 3, 2]);
    assert_eq!(split_counts(4, [0.0, 0.0, 1.0]), [0, 0, 4]);
    assert_eq!(split_counts(3, [0.8, 0.1, 0.1]), [2, 1, 0]);
    for n in 1..60u64 {
        for s in [
            [0.8, 0.1, 0.1],
            [0.7, 0.2, 0.1],
            [1.0, 0.0, 0.0],
            [0.0, 3.0, 1.0],
            [0.33, 0.33, 0.34],
        ] {
            let c = split_counts(n, s);
            assert_eq!(c.iter().sum::<u64>(), n, "{n} {s:?}");
            let total: f64 = s.iter().sum();
            for i in 0..3 {
                assert!(
                    (c[i] as f64 - n as f64 * s[i] / total).abs() <= 1.0,
                    "{n} {s:?} {c:?}"
                );
            }
        }
    }
    assert_eq!(parse_split("0.8,0.1,0.1").unwrap(), [0.8, 0.1, 0.1]);
    assert_eq!(parse_split("0, 0, 1").unwrap(), [0.0, 0.0, 1.0]);
    for bad in [
        "0.8,0.2", "1,2,3,4", "a,b,c", "-1,1,1", "0,0,0", "1,nan,1", "1,inf,1", "",
    ] {
        let e = parse_split(bad).unwrap_err().to_string();
        assert!(e.contains("--split"), "`{bad}`: {e}");
    }
    let rig = Rig::load_default().unwrap();
    let renderer = Renderer::new(&rig).unwrap();
    let out = tmp_dir("bad");
    let zero = DatasetOptions {
        out: out.clone(),
        frames: 0,
        seed: 1,
        split: [0.8, 0.1, 0.1],
        force: false,
        rgb: false,
    };
    let e = write_dataset(&renderer, &zero, || {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("--frames"), "{e}");
    let neg = DatasetOptions {
        frames: 1,
        split: [0.5, -0.5, 1.0],
        ..zero.clone()
    };
    assert!(write_dataset(&renderer, &neg, || {})
        .unwrap_err()
        .to_string()
        .contains("--split"));
    assert!(!out.exists(), "a refused run created {}", out.display());
    let e = Rig::load(&root().join("no_such_rig"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no_such_rig"), "{e}");
}

/// The hand-built scene: one 2 m cube 10 m ahead of the ego, one bus on its left.
fn cube_scene() -> Scene {
    let mut scene = Scene::empty(Ground::Terrain);
    scene.ego = Some(EGO);
    let cube = Rect {
        center: DVec2::new(10.0, 0.0),
        yaw: 0.3,
        half_len: 1.0,
        half_wid: 1.0,
    };
    scene.objects.push(Object {
        rect: cube,
        z0: 0.0,
        z1: 2.0,
        class: Class::Obstacle,
        color: cam::WALL,
        group: 1,
    });
    let bus = Rect {
        center: DVec2::new(-2.0, 6.0),
        yaw: 0.0,
        half_len: 6.0,
        half_wid: 1.25,
    };
    scene.objects.push(Object {
        rect: bus,
        z0: 0.0,
        z1: 3.2,
        class: Class::Bus,
        color: cam::BUS,
        group: 2,
    });
    scene
}

/// Independent reference for the label of a scene without roads: point-in-box sampling
/// along each camera segment (1 mm steps) instead of slab tests.
fn brute_force_label(rig: &Rig, scene: &Scene, grid: &BevGrid, r: usize, c: usize) -> Class {
    let g = grid.pixel_to_ground(c as f64, r as f64);
    if scene.ego.unwrap().contains(g) {
        return Class::Car;
    }
    let owner = scene
        .objects
        .iter()
        .filter(|o| o.rect.contains(g))
        .max_by(|a, b| a.z1.total_cmp(&b.z1));
    let (class, target, group) = match owner {
        Some(o) => (o.class, DVec3::new(g.x, g.y, o.z1), o.group),
        None => (Class::Vegetation, DVec3::new(g.x, g.y, 0.0), 0),
    };
    for p in &rig.cameras {
        let m = CameraModel::new(p);
        let Some(px) = m.project(target) else {
            continue;
        };
        if px.x < -0.5
            || px.x >= m.width as f64 - 0.5
            || px.y < -0.5
            || px.y >= m.height as f64 - 0.5
        {
            continue;
        }
        let c0 = m.center();
        let blocked = scene
            .objects
            .iter()
            .filter(|o| o.group != group)
            .any(|o| segment_enters(c0, target, o));
        if !blocked {
            return class;
        }
    }
    Class::Occluded
}

/// Whether the segment a -> b passes through the inside of `o`, by sampling points 1 mm
/// apart on the part of the segment that comes within the box's circumcircle (2D).
fn segment_enters(a: DVec3, b: DVec3, o: &Object) -> bool {
    let radius = o.rect.half_len.hypot(o.rect.half_wid);
    let (p, d) = (
        DVec2::new(a.x, a.y) - o.rect.center,
        DVec2::new(b.x - a.x, b.y - a.y),
    );
    // |p + t d|^2 <= r^2
    let (qa, qb, qc) = (d.dot(d), 2.0 * p.dot(d), p.dot(p) - radius * radius);
    let disc = qb * qb - 4.0 * qa * qc;
    if qa == 0.0 || disc < 0.0 {
        return false;
    }
    let (t0, t1) = (
        ((-qb - disc.sqrt()) / (2.0 * qa)).max(0.0),
        ((-qb + disc.sqrt()) / (2.0 * qa)).min(1.0),
    );
    if t0 >= t1 {
        return false;
    }
    let steps = ((t1 - t0) * (b - a).length() / 0.001).ceil() as usize;
    (0..=steps).any(|k| {
        let t = t0 + (t1 - t0) * k as f64 / steps.max(1) as f64;
        if t <= 0.0 || t >= 1.0 {
            return false;
        }
        let q = a + (b - a) * t;
        let l = o.rect.to_local(DVec2::new(q.x, q.y));
        l.x.abs() < o.rect.half_len && l.y.abs() < o.rect.half_wid && q.z > o.z0 && q.z < o.z1
    })
}

fn class_at(img: &image::RgbImage, grid: &BevGrid, x: f64, y: f64) -> Class {
    let p = grid.ground_to_pixel(x, y);
    let px = img.get_pixel(p.x.round() as u32, p.y.round() as u32).0;
    *Class::ALL.iter().find(|c| c.bev_color() == px).unwrap()
}

#[test]
fn occlusion_matches_brute_force_ray_casting() {
    let rig = Rig::load_default().unwrap();
    let renderer = Renderer::new(&rig).unwrap();
    let grid = BevGrid::from_drone(&rig.drone);
    let scene = cube_scene();
    let f = renderer.render(&scene);

    // Analytic spots: the cube, its shadow, the free ground before it, the blind ring
    // around the ego (front camera at x 1.7, z 1.4 sees the ground from x = 3.59 on).
    assert_eq!(class_at(&f.bev, &grid, 10.0, 0.0), Class::Obstacle);
    assert_eq!(class_at(&f.bev, &grid, 14.0, 0.0), Class::Occluded);
    assert_eq!(class_at(&f.bev, &grid, 30.0, 0.5), Class::Occluded);
    assert_eq!(class_at(&f.bev, &grid, 6.0, 0.0), Class::Vegetation);
    assert_eq!(class_at(&f.bev, &grid, 14.0, 6.0), Class::Vegetation);
    assert_eq!(class_at(&f.bev, &grid, 3.2, 0.0), Class::Occluded);
    assert_eq!(class_at(&f.bev, &grid, 4.0, 0.0), Class::Vegetation);
    assert_eq!(class_at(&f.bev, &grid, 0.5, 0.0), Class::Car);
    assert_eq!(class_at(&f.bev, &grid, -2.0, 6.0), Class::Bus);
    assert_eq!(class_at(&f.bev, &grid, -2.0, 15.0), Class::Occluded);

    // Every cell against the brute-force reference. Sampling can only miss a box that a
    // segment grazes by under a millimetre, so a handful of cells may differ.
    let (w, h) = (grid.width, grid.height);
    let mismatches: Vec<(usize, usize)> = (0..h)
        .into_par_iter()
        .flat_map_iter(|r| {
            let (rig, scene, grid, f) = (&rig, &scene, &grid, &f);
            (0..w).filter_map(move |c| {
                let want = brute_force_label(rig, scene, grid, r, c);
                let got = f.bev.get_pixel(c as u32, r as u32).0;
                (got != want.bev_color()).then_some((r, c))
            })
        })
        .collect();
    let occluded = f
        .bev
        .pixels()
        .filter(|p| p.0 == Class::Occluded.bev_color())
        .count();
    eprintln!(
        "{occluded} occluded cells, {} differ from the brute force: {:?}",
        mismatches.len(),
        mismatches
    );
    assert!(occluded > 20_000, "only {occluded} occluded cells");
    assert!(
        mismatches.len() <= 20,
        "{} cells differ from the brute force, e.g. {:?}",
        mismatches.len(),
        &mismatches[..mismatches.len().min(10)]
    );
}

#[test]
fn camera_rays_hit_what_is_in_front_of_them() {
    let rig = Rig::load_default().unwrap();
    let renderer = Renderer::new(&rig).unwrap();
    let f = renderer.render(&cube_scene());
    let front = &f.cameras[0];
    let m = CameraModel::new(&rig.cameras[0]);
    // The optical axis (horizontal, 1.4 m up) meets the cube's face.
    assert_eq!(front.get_pixel(482, 302).0, cam::WALL);
    // Straight down the image: terrain, and sky at the top row.
    assert_eq!(front.get_pixel(482, 600).0, cam::TERRAIN);
    assert_eq!(front.get_pixel(482, 0).0, cam::SKY);
    // A pixel's colour is the cube's exactly when its ray meets the cube before the ground
    // (independent check: march the ray in 1 cm steps).
    let cube = cube_scene().objects[0];
    let c0 = m.center();
    for (u, v) in [
        (400, 300),
        (560, 330),
        (482, 360),
        (300, 310),
        (650, 290),
        (482, 250),
        (482, 230),
    ] {
        let d = m.pixel_ray(u as f64, v as f64);
        let hit = (1..4000)
            .map(|k| c0 + d * (k as f64 * 0.01))
            .take_while(|q| q.z > 0.0)
            .any(|q| cube.rect.contains(DVec2::new(q.x, q.y)) && q.z < cube.z1);
        let px = front.get_pixel(u, v).0;
        assert_eq!(px == cam::WALL, hit, "pixel ({u}, {v}) = {px:?}");
    }
    // The bus is on the left camera's image, ego not on any.
    assert!(f.cameras[2].pixels().any(|p| p.0 == cam::BUS));
    assert!(!f.cameras[1].pixels().any(|p| p.0 == cam::CAR));
}

#[test]
fn every_class_appears_in_forty_frames() {
    let rig = Rig::load_default().unwrap();
    let renderer = Renderer::new(&rig).unwrap();
    let counts: Vec<[u64; 10]> = (0..40u64)
        .into_par_iter()
        .map(|i| renderer.render(&Scene::random(1, i)).class_counts())
        .collect();
    let mut total = [0u64; 10];
    for c in &counts {
        for k in 0..10 {
            total[k] += c[k];
        }
    }
    for c in Class::ALL {
        assert!(
            total[c.index()] > 0,
            "class {} missing in 40 frames: {total:?}",
            c.name()
        );
    }
    assert_eq!(total.iter().sum::<u64>(), 40 * 964 * 604);
    // Road users stand where they belong: every vehicle's centre is on road or parking.
    for i in 0..10 {
        let s = Scene::random(1, i);
        for o in &s.objects {
            if matches!(o.class, Class::Car | Class::Truck | Class::Bus) {
                let g = s.ground_at(o.rect.center);
                assert!(
                    matches!(g, Ground::Road | Ground::Parking),
                    "frame {i}: {:?} centre on {g:?}",
                    o.class
                );
            }
        }
    }
}

#[test]
fn rgb_renders_are_deterministic_and_follow_the_classes() {
    let rig = Rig::load_default().unwrap();
    let renderer = Renderer::new(&rig).unwrap();
    let scene = Scene::random(3, 2);
    let light = Lighting::random(3, 2);
    assert!(
        light != Lighting::random(3, 3),
        "the light does not change per frame"
    );
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let a = one.install(|| renderer.render_with(&scene, Some(&light)));
    let b = renderer.render_with(&scene, Some(&light));
    assert!(a == b, "RGB renders differ between thread counts");
    let plain = renderer.render(&scene);
    assert!(plain.rgb.is_empty());
    assert!(plain.cameras == a.cameras && plain.bev == a.bev);
    assert_eq!(a.rgb.len(), 4);
    let mean = |cls: &image::RgbImage, rgb: &image::RgbImage, colors: &[[u8; 3]]| {
        let (mut sum, mut n) = ([0f64; 3], 0usize);
        for (c, p) in cls.pixels().zip(rgb.pixels()) {
            if colors.contains(&c.0) {
                for i in 0..3 {
                    sum[i] += p.0[i] as f64;
                }
                n += 1;
            }
        }
        (sum.map(|s| s / n.max(1) as f64), n)
    };
    for (cls, rgb) in a.cameras.iter().zip(&a.rgb) {
        assert_eq!(cls.dimensions(), rgb.dimensions());
        let distinct: HashSet<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
        assert!(
            distinct.len() > 2000,
            "only {} colours: not photo-like",
            distinct.len()
        );
        let (sky, n_sky) = mean(cls, rgb, &[cam::SKY]);
        assert!(
            n_sky > 1000 && sky[2] > sky[0],
            "sky is not blue-ish: {sky:?}"
        );
        let (road, n_road) = mean(cls, rgb, &[cam::ROAD]);
        let (walk, n_walk) = mean(cls, rgb, &[cam::SIDEWALK]);
        if n_road > 1000 && n_walk > 1000 {
            assert!(
                road.iter().sum::<f64>() < walk.iter().sum::<f64>(),
                "road {road:?} vs sidewalk {walk:?}"
            );
        }
        let (green, n_green) = mean(cls, rgb, &[cam::TERRAIN, cam::VEGETATION]);
        if n_green > 1000 {
            assert!(
                green[1] > green[2] && green[1] > green[0],
                "vegetation is not green: {green:?}"
            );
        }
    }
}
