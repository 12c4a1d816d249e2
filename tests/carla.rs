//! CARLA camera definitions -> rig folders (bev::carla, examples/rig --from-carla): the known
//! rig's homographies, CARLA's own projection rebuilt here from its axis conventions for
//! arbitrary poses, a dataset rendered on a converted rig, and bad entries named.

use std::path::{Path, PathBuf};

use bevrt::bev::carla::{convert_file, parse_carla_json};
use bevrt::bev::geometry::{rows, RigGeometry};
use bevrt::bev::{CameraModel, CameraParams, Rig};
use bevrt::synth::dataset::DatasetOptions;
use bevrt::synth::{write_dataset, Renderer};
use glam::DVec3;

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt-carla-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One CARLA entry as JSON.
fn entry(pos: [f64; 3], rpy: [f64; 3], fov: f64, size: (u32, u32)) -> String {
    format!(
        "{{\"x\": {:?}, \"y\": {:?}, \"z\": {:?}, \"roll\": {:?}, \"pitch\": {:?}, \"yaw\": {:?}, \
         \"fov\": {:?}, \"image_size_x\": {}, \"image_size_y\": {}}}",
        pos[0], pos[1], pos[2], rpy[0], rpy[1], rpy[2], fov, size.0, size.1
    )
}

/// Horizontal field of view (degrees) of focal length `f` over `w` pixels.
fn fov_of(f: f64, w: f64) -> f64 {
    2.0 * (w / 2.0 / f).atan().to_degrees()
}

/// The shipped 1_FRLR rig in CARLA's terms (its cameras with square pixels, fy = fx: CARLA
/// renders square pixels; 1_FRLR's cameras were resized after rendering, fy != fx).
fn frlr_json() -> String {
    let cam = fov_of(278.283, 964.0);
    let drone = fov_of(682.578, 964.0);
    let s = (964, 604);
    format!(
        "{{\"front\": {}, \"rear\": {}, \"left\": {}, \"right\": {}, \"drone\": {}}}",
        entry([1.7, 0.0, 1.4], [0.0, 0.0, 0.0], cam, s),
        entry([-0.6, 0.0, 1.4], [0.0, 0.0, 180.0], cam, s),
        entry([0.5, -0.5, 1.5], [0.0, 0.0, -90.0], cam, s),
        entry([0.5, 0.5, 1.5], [0.0, 0.0, 90.0], cam, s),
        entry([0.0, 0.0, 50.0], [0.0, -90.0, 0.0], drone, s),
    )
}

fn write(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("cameras.json");
    std::fs::write(&p, text).unwrap();
    p
}

fn max_rel_diff(a: &glam::DMat3, b: &glam::DMat3) -> f64 {
    let (a, b) = (rows(a), rows(b));
    let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut d = 0.0f64;
    for i in 0..3 {
        for j in 0..3 {
            d = d.max((a[i][j] - b[i][j]).abs() / scale);
        }
    }
    d
}

#[test]
fn carla_description_of_the_known_rig_gives_its_homographies() {
    let dir = temp("known");
    let rig = convert_file(&write(&dir, &frlr_json()), &dir.join("rig")).unwrap();
    let mut known = Rig::load_default().unwrap();
    for c in &mut known.cameras {
        c.fy = c.fx;
    }
    assert_eq!(rig.camera_names(), known.camera_names());
    for (got, want) in rig.cameras.iter().zip(&known.cameras) {
        // The angles come out as the rig files write them: a pure yaw, sign flipped.
        assert_eq!(
            (got.yaw, got.pitch, got.roll),
            (want.yaw, want.pitch, want.roll),
            "{}",
            got.name
        );
        assert_eq!(
            (got.x_cam, got.y_cam, got.z_cam, got.px, got.py),
            (want.x_cam, want.y_cam, want.z_cam, want.px, want.py),
            "{}",
            got.name
        );
        assert!(
            (got.fx - want.fx).abs() < 1e-9 && got.fy == got.fx,
            "{}",
            got.name
        );
    }
    let d = &rig.drone;
    assert_eq!(
        (d.x_cam, d.y_cam, d.z_cam, d.px, d.py),
        (0.0, 0.0, 50.0, 482.0, 302.0)
    );
    assert!((d.fx - 682.578).abs() < 1e-9 && (d.fy - 682.578).abs() < 1e-9);
    for size in [None, Some((64, 128)), Some((128, 256))] {
        let (a, b) = (
            RigGeometry::new(&rig, size).unwrap(),
            RigGeometry::new(&known, size).unwrap(),
        );
        assert_eq!((a.grid.height, a.grid.width), (b.grid.height, b.grid.width));
        for k in 0..4 {
            let d1 = max_rel_diff(&a.image_to_bev[k], &b.image_to_bev[k]);
            let d2 = max_rel_diff(
                &a.bev_to_camera_normalized[k],
                &b.bev_to_camera_normalized[k],
            );
            assert!(
                d1 < 1e-9 && d2 < 1e-9,
                "camera {k} at {size:?}: {d1:e} {d2:e}"
            );
        }
    }
    // The written files are rig files: loading the folder again gives the same cameras.
    let again = Rig::load(&dir.join("rig")).unwrap();
    assert_eq!(again.cameras, rig.cameras);
    let text = std::fs::read_to_string(dir.join("rig/left.yaml")).unwrap();
    assert!(
        text.contains("yaw: 90.0") && text.contains("YCam: 0.5"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// CARLA's projection of a CARLA-frame point, from its conventions stated independently of
/// the converter: the optical axis from yaw (towards +y, right) and pitch (towards +z, up) in
/// spherical form, the image's right axis the horizontal right turned about the optical axis
/// by the roll (positive roll lowers it), up = forward x right (the frame's handedness is in
/// the component order only); square pixels, principal point at the centre.
fn carla_project(c: &[f64; 9], p: DVec3) -> Option<(f64, f64)> {
    let [x, y, z, roll, pitch, yaw, fov, w, h] = *c;
    let (yw, pt, rl) = (yaw.to_radians(), pitch.to_radians(), roll.to_radians());
    let fwd = DVec3::new(pt.cos() * yw.cos(), pt.cos() * yw.sin(), pt.sin());
    let right0 = DVec3::new(-yw.sin(), yw.cos(), 0.0);
    let up0 = fwd.cross(right0);
    let right = right0 * rl.cos() - up0 * rl.sin();
    let up = fwd.cross(right);
    let d = p - DVec3::new(x, y, z);
    let depth = d.dot(fwd);
    if depth <= 1e-6 {
        return None;
    }
    let f = w / (2.0 * (fov.to_radians() / 2.0).tan());
    Some((
        w / 2.0 + f * d.dot(right) / depth,
        h / 2.0 - f * d.dot(up) / depth,
    ))
}

#[test]
fn converted_cameras_project_like_carla_for_any_pose() {
    // A fixed pseudo-random sequence (SplitMix64), so failures reproduce.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = |lo: f64, hi: f64| {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut checked = 0;
    for case in 0..40 {
        // Some cases on the gimbal-lock pitches the decomposition treats apart.
        let pitch = match case % 8 {
            0 => -90.0,
            1 => 90.0,
            _ => rnd(-89.0, 89.0),
        };
        let c = [
            rnd(-3.0, 3.0),
            rnd(-2.0, 2.0),
            rnd(0.3, 3.0),
            rnd(-180.0, 180.0),
            pitch,
            rnd(-180.0, 180.0),
            rnd(30.0, 150.0),
            640.0,
            400.0,
        ];
        let json = format!(
            "{{\"front\": {e}, \"rear\": {e}, \"left\": {e}, \"right\": {e}, \"drone\": {d}}}",
            e = entry(
                [c[0], c[1], c[2]],
                [c[3], c[4], c[5]],
                c[6],
                (c[7] as u32, c[8] as u32)
            ),
            d = entry([0.0, 0.0, 40.0], [0.0, -90.0, 0.0], 90.0, (400, 200))
        );
        let cams = parse_carla_json(&json, Path::new("random.json")).unwrap();
        let params: CameraParams = cams[0].to_params();
        let model = CameraModel::new(&params);
        for _ in 0..50 {
            let p = DVec3::new(rnd(-30.0, 30.0), rnd(-30.0, 30.0), rnd(-5.0, 10.0));
            // Points in front and imaged within a frame's width of the image (far outside,
            // grazing rays magnify the 1e-9 degree rounding of the written angles).
            let Some((u, v)) = carla_project(&c, p) else {
                continue;
            };
            if !((-c[7]..2.0 * c[7]).contains(&u) && (-c[8]..2.0 * c[8]).contains(&v)) {
                continue;
            }
            // The rig frame mirrors y (left instead of right).
            let got = model
                .project(DVec3::new(p.x, -p.y, p.z))
                .unwrap_or_else(|| panic!("case {case}: {p} is in front of the CARLA camera"));
            let err = (got.x - u).abs().max((got.y - v).abs());
            // The written angles are rounded to 1e-9 degrees: ~1e-8 px here.
            assert!(
                err < 1e-6,
                "case {case} {c:?} {params:?}: {p} -> ({u}, {v}) vs {got}"
            );
            checked += 1;
        }
    }
    assert!(checked > 300, "{checked}");
}

#[test]
fn make_dataset_renders_on_a_converted_rig() {
    let dir = temp("render");
    let (s, f) = ((480, 300), 100.0);
    let json = format!(
        "{{\"front\": {}, \"rear\": {}, \"left\": {}, \"right\": {}, \"drone\": {}}}",
        entry([1.5, 0.0, 1.6], [0.0, -5.0, 0.0], f, s),
        entry([-1.0, 0.0, 1.6], [0.0, -5.0, 180.0], f, s),
        entry([0.4, -0.6, 1.5], [0.0, -10.0, -90.0], f, s),
        entry([0.4, 0.6, 1.5], [0.0, -10.0, 90.0], f, s),
        entry([0.0, 0.0, 40.0], [0.0, -90.0, 0.0], 80.0, (400, 200)),
    );
    let rig = convert_file(&write(&dir, &json), &dir.join("rig")).unwrap();
    let renderer = Renderer::new(&rig).unwrap();
    let opts = DatasetOptions {
        out: dir.join("set"),
        frames: 2,
        seed: 5,
        split: [0.0, 0.0, 1.0],
        force: false,
        rgb: true,
    };
    let stats = write_dataset(&renderer, &opts, || {}).unwrap();
    assert_eq!(stats.counts, [0, 0, 2]);
    for (folder, size) in [
        ("front", s),
        ("right-rgb", s),
        ("bev+occlusion", (400, 200)),
    ] {
        for name in ["000000.png", "000001.png"] {
            let img = image::open(dir.join("set/test").join(folder).join(name)).unwrap();
            assert_eq!((img.width(), img.height()), size, "{folder}/{name}");
        }
    }
    // The cameras see the scene: every front image holds more than one class.
    let front = image::open(dir.join("set/test/front/000000.png"))
        .unwrap()
        .to_rgb8();
    let first = front.get_pixel(0, 0);
    assert!(front.pixels().any(|p| p != first), "front image is uniform");
    let _ = std::fs::remove_dir_all(&dir);
}

fn err_of(json: &str) -> String {
    parse_carla_json(json, Path::new("cams.json"))
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_entries_are_named() {
    let good = frlr_json();
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    let with = |cam: &str, key: &str, value: Option<serde_json::Value>| {
        let mut v = v.clone();
        let e = v[cam].as_object_mut().unwrap();
        match value {
            Some(x) => e.insert(key.into(), x),
            None => e.remove(key),
        };
        v.to_string()
    };
    assert!(parse_carla_json(&good, Path::new("cams.json")).is_ok());
    let cases = [
        (with("front", "fov", None), ["front.fov", "missing"]),
        (
            with("rear", "x", Some("nan".into())),
            ["rear.x", "expected a number"],
        ),
        (
            with("left", "fov", Some(180.0.into())),
            ["left.fov", "(0, 180)"],
        ),
        (
            with("left", "fov", Some((-10.0).into())),
            ["left.fov", "(0, 180)"],
        ),
        (
            with("right", "image_size_x", Some(0.into())),
            ["right.image_size_x", "whole number"],
        ),
        (
            with("right", "image_size_y", Some(12.5.into())),
            ["right.image_size_y", "whole number"],
        ),
        (
            with("drone", "pitch", Some((-45.0).into())),
            ["drone.pitch", "straight down"],
        ),
        (
            with("front", "yaw", Some(serde_json::Value::Null)),
            ["front.yaw", "expected a number"],
        ),
    ];
    for (json, want) in &cases {
        let e = err_of(json);
        assert!(e.contains("cams.json"), "{e}");
        for w in want {
            assert!(e.contains(w), "expected `{w}` in: {e}");
        }
    }
    let mut extra = v.clone();
    extra["top"] = v["front"].clone();
    let e = err_of(&extra.to_string());
    assert!(e.contains("top") && e.contains("unknown camera"), "{e}");
    let mut missing = v.clone();
    missing.as_object_mut().unwrap().remove("drone");
    let e = err_of(&missing.to_string());
    assert!(e.contains("drone") && e.contains("missing"), "{e}");
    let e = err_of("[1, 2]");
    assert!(e.contains("cams.json") && e.contains("object"), "{e}");
    let e = err_of("{\"front\": ");
    assert!(e.contains("not valid JSON"), "{e}");
    // A file that does not exist is named too.
    let e = convert_file(Path::new("/no/such/cams.json"), &temp("none"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/no/such/cams.json"), "{e}");
}
