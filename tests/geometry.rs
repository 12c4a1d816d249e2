//! Analytic geometry tests on the shipped Cam2BEV 1_FRLR rig and hand-built rigs.

use bevrt::bev::geometry::{rows, RigGeometry};
use bevrt::bev::{
    bev_to_camera_normalized, image_to_bev, in_half_space, BevGrid, CameraModel, CameraParams,
    CropResize, Rig,
};
use glam::{DMat3, DVec3};
use std::path::{Path, PathBuf};

fn rig() -> Rig {
    Rig::load(&Rig::default_dir()).expect("shipped rig loads")
}

fn models(rig: &Rig) -> Vec<CameraModel> {
    rig.cameras.iter().map(CameraModel::new).collect()
}

/// Drone of 1_FRLR: fx = fy = 682.578, Z = 50 -> 13.65156 px/m, 964 x 604, ego at (482, 302).
const PPM: f64 = 682.578 / 50.0;

#[test]
fn rig_order_and_values() {
    let r = rig();
    let names: Vec<&str> = r.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["front", "rear", "left", "right"]);
    let left = r.camera("left").unwrap();
    assert_eq!(
        (left.yaw, left.x_cam, left.y_cam, left.z_cam),
        (90.0, 0.5, 0.5, 1.5)
    );
    assert_eq!(r.drone.z_cam, 50.0);
    assert!(r.camera("top").is_none());
}

#[test]
fn bev_grid_from_drone() {
    let g = BevGrid::from_drone(&rig().drone);
    assert_eq!((g.height, g.width), (604, 964));
    assert!((g.extent_x - 964.0 / PPM).abs() < 1e-9 && (g.extent_x - 70.6146).abs() < 1e-3);
    assert!((g.extent_y - 44.2440).abs() < 1e-3);
    assert!((g.px_per_m_row - PPM).abs() < 1e-9 && (g.px_per_m_col - PPM).abs() < 1e-9);
    assert_eq!((g.shift_row, g.shift_col), (302.0, 482.0));
    // 10 m ahead and 5 m left of the origin: right of and above the centre.
    let p = g.ground_to_pixel(10.0, 5.0);
    assert!((p.x - (482.0 + 10.0 * PPM)).abs() < 1e-9 && (p.y - (302.0 - 5.0 * PPM)).abs() < 1e-9);
    let back = g.pixel_to_ground(p.x, p.y);
    assert!((back.x - 10.0).abs() < 1e-12 && (back.y - 5.0).abs() < 1e-12);
}

#[test]
fn camera_center_and_axes() {
    let r = rig();
    for (m, p) in models(&r).iter().zip(&r.cameras) {
        let c = m.center();
        assert!(
            (c - DVec3::new(p.x_cam, p.y_cam, p.z_cam)).length() < 1e-12,
            "{}",
            m.name
        );
        // R is a rotation.
        assert!(((m.r * m.r.transpose()) - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-12));
        assert!((m.r.determinant() - 1.0).abs() < 1e-12);
        // The optical axis is horizontal and points along the yaw (pitch = roll = 0 here).
        let axis = m.pixel_ray(p.px, p.py);
        let yaw = p.yaw.to_radians();
        assert!(
            (axis - DVec3::new(yaw.cos(), yaw.sin(), 0.0)).length() < 1e-12,
            "{}: {axis:?}",
            m.name
        );
        assert_eq!((m.width, m.height), (964, 604));
    }
    // Front camera: a point 10 m ahead, 1 m left and on the ground lands left of and below the
    // principal point: u = px - fx·1/(10-1.7), v = py + fy·1.4/(10-1.7).
    let f = &models(&r)[0];
    let uv = f.project(DVec3::new(10.0, 1.0, 0.0)).unwrap();
    assert!((uv.x - (482.0 - 278.283 / 8.3)).abs() < 1e-9);
    assert!((uv.y - (302.0 + 408.1295 * 1.4 / 8.3)).abs() < 1e-9);
    // P = K [R|t] agrees with project().
    let p = f.projection();
    let x = [10.0, 1.0, 0.0, 1.0];
    let h: Vec<f64> = (0..3)
        .map(|i| (0..4).map(|k| p[i][k] * x[k]).sum())
        .collect();
    assert!((h[0] / h[2] - uv.x).abs() < 1e-9 && (h[1] / h[2] - uv.y).abs() < 1e-9);
}

#[test]
fn pixel_ray_passes_through_projected_point() {
    let r = rig();
    for m in models(&r) {
        let yaw = m.yaw_rad;
        let p = DVec3::new(
            0.5 + 8.0 * yaw.cos() - 2.0 * yaw.sin(),
            8.0 * yaw.sin() + 2.0 * yaw.cos(),
            0.3,
        );
        let uv = m.project(p).expect("in front");
        let ray = m.pixel_ray(uv.x, uv.y);
        let to_p = (p - m.center()).normalize();
        assert!((ray - to_p).length() < 1e-9, "{}", m.name);
    }
}

#[test]
fn ground_point_through_ipm_lands_on_its_bev_cell() {
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    for m in models(&r) {
        let ipm = image_to_bev(&m, &g).unwrap();
        let (c, s) = (m.yaw_rad.cos(), m.yaw_rad.sin());
        let mut checked = 0;
        for fwd in [3.0, 6.0, 12.0, 25.0] {
            for side in [-6.0, -2.0, 0.0, 3.0, 7.5] {
                let x = m.center().x + fwd * c - side * s;
                let y = m.center().y + fwd * s + side * c;
                let Some(uv) = m.project(DVec3::new(x, y, 0.0)) else {
                    panic!("{} point behind", m.name)
                };
                if uv.x < 0.0 || uv.y < 0.0 || uv.x > 963.0 || uv.y > 603.0 {
                    continue;
                }
                let b = ipm * DVec3::new(uv.x, uv.y, 1.0);
                let (bu, bv) = (b.x / b.z, b.y / b.z);
                // Expected cell from the metric position alone (notes: shift = (302, 482)).
                let (eu, ev) = (482.0 + x * PPM, 302.0 - y * PPM);
                assert!(
                    (bu - eu).abs() < 1e-6 && (bv - ev).abs() < 1e-6,
                    "{}: ({bu},{bv}) vs ({eu},{ev})",
                    m.name
                );
                assert_eq!((bu.round(), bv.round()), (eu.round(), ev.round()));
                checked += 1;
            }
        }
        assert!(
            checked >= 10,
            "{}: only {checked} points inside the image",
            m.name
        );
    }
}

#[test]
fn point_behind_camera_has_non_positive_depth() {
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    for m in models(&r) {
        let (c, s) = (m.yaw_rad.cos(), m.yaw_rad.sin());
        let behind = m.center() - DVec3::new(5.0 * c, 5.0 * s, m.center().z);
        let p = m.projection();
        let w: f64 = (0..3)
            .map(|k| p[2][k] * [behind.x, behind.y, behind.z][k])
            .sum::<f64>()
            + p[2][3];
        assert!(w <= 0.0, "{}: third component {w}", m.name);
        assert!(m.project(behind).is_none());
        // The same through the BEV homography P·M and through H_norm.
        let bev = g.ground_to_pixel(behind.x, behind.y);
        assert!((m.bev_to_image(&g) * DVec3::new(bev.x, bev.y, 1.0)).z <= 0.0);
        let hn = bev_to_camera_normalized(&m, &g, 256, 512).unwrap();
        let (nx, ny) = bev_normalized(&g, bev.x, bev.y, 256, 512);
        assert!((hn * DVec3::new(nx, ny, 1.0)).z <= 0.0, "{}", m.name);
        // ... and a point in front is positive.
        let front = m.center() + DVec3::new(8.0 * c, 8.0 * s, -m.center().z);
        let bev = g.ground_to_pixel(front.x, front.y);
        let (nx, ny) = bev_normalized(&g, bev.x, bev.y, 256, 512);
        assert!((hn * DVec3::new(nx, ny, 1.0)).z > 0.0, "{}", m.name);
    }
}

/// Native BEV pixel -> normalized network BEV coordinates, straight from the notes' To, Ko, So.
fn bev_normalized(g: &BevGrid, u: f64, v: f64, h: usize, w: usize) -> (f64, f64) {
    let (h, w) = (h as f64, w as f64);
    let hb = h / w * g.width as f64;
    let nu = u * w / g.width as f64;
    let nv = (v - (g.height as f64 - hb) / 2.0) * h / hb;
    (2.0 * nu / w - 1.0, 2.0 * nv / h - 1.0)
}

#[test]
fn front_hnorm_matches_the_notes_check_value() {
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    let hn = rows(
        &bev_to_camera_normalized(&CameraModel::new(r.camera("front").unwrap()), &g, 256, 512)
            .unwrap(),
    );
    let s = 35.3073 / hn[2][0];
    assert!(s > 0.0, "third component must keep the depth sign");
    let expect = [
        [0.0, 10.1924, 0.0],
        [0.0, 0.0, 2.37088],
        [35.3073, 0.0, -1.7],
    ];
    for i in 0..3 {
        for j in 0..3 {
            assert!(
                (hn[i][j] * s - expect[i][j]).abs() < 2e-4,
                "[{i}][{j}] = {} vs {}",
                hn[i][j] * s,
                expect[i][j]
            );
        }
    }
}

#[test]
fn hnorm_maps_ground_points_like_projection_then_crop_resize() {
    // Independent route: ground point -> P -> native camera pixel -> network camera pixel
    // (scale w/Wc, crop oy) -> normalized; ground point -> BEV pixel -> normalized BEV.
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    for (h, w) in [(256usize, 512usize), (128, 256), (100, 300)] {
        for m in models(&r) {
            let hn = bev_to_camera_normalized(&m, &g, h, w).unwrap();
            let s = w as f64 / m.width as f64;
            let oy = (s * m.height as f64 - h as f64) / 2.0;
            let (c, sn) = (m.yaw_rad.cos(), m.yaw_rad.sin());
            for (fwd, side) in [(4.0, 0.0), (9.0, -3.0), (15.0, 5.0)] {
                let p = DVec3::new(
                    m.center().x + fwd * c - side * sn,
                    m.center().y + fwd * sn + side * c,
                    0.0,
                );
                let uv = m.project(p).unwrap();
                let (cx, cy) = (
                    2.0 * uv.x * s / w as f64 - 1.0,
                    2.0 * (uv.y * s - oy) / h as f64 - 1.0,
                );
                let b = g.ground_to_pixel(p.x, p.y);
                let (bx, by) = bev_normalized(&g, b.x, b.y, h, w);
                let q = hn * DVec3::new(bx, by, 1.0);
                assert!(q.z > 0.0);
                assert!(
                    (q.x / q.z - cx).abs() < 1e-9 && (q.y / q.z - cy).abs() < 1e-9,
                    "{} at {h}x{w}",
                    m.name
                );
            }
        }
    }
}

#[test]
fn hnorm_is_the_same_at_every_level_of_one_aspect() {
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    for m in models(&r) {
        let base = rows(&bev_to_camera_normalized(&m, &g, 256, 512).unwrap());
        let scale = base.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        for (h, w) in [(128, 256), (64, 128), (32, 64), (16, 32), (8, 16)] {
            let other = rows(&bev_to_camera_normalized(&m, &g, h, w).unwrap());
            for i in 0..3 {
                for j in 0..3 {
                    assert!(
                        (other[i][j] - base[i][j]).abs() < 1e-9 * scale,
                        "{} {h}x{w} [{i}][{j}]",
                        m.name
                    );
                }
            }
        }
        // What is NOT invariant: another aspect crops differently, so the matrix changes.
        let other = rows(&bev_to_camera_normalized(&m, &g, 256, 400).unwrap());
        let diff = (0..9)
            .map(|k| (other[k / 3][k % 3] - base[k / 3][k % 3]).abs())
            .fold(0.0, f64::max);
        assert!(
            diff > 1e-3 * scale,
            "{}: aspect change should change H_norm",
            m.name
        );
    }
}

#[test]
fn hnorm_rejects_tall_network_sizes() {
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    let m = CameraModel::new(&r.cameras[0]);
    for (h, w) in [(512, 256), (0, 512), (256, 0)] {
        let e = bev_to_camera_normalized(&m, &g, h, w)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("front") && e.contains(&format!("{h}x{w}")),
            "{e}"
        );
    }
}

#[test]
fn half_space_by_azimuth() {
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    let ms = models(&r);
    let at = |x: f64, y: f64| g.ground_to_pixel(x, y);
    let cases = [
        // (x, y), expected [front, rear, left, right]
        ((10.0, 0.0), [true, false, false, false]),
        ((-10.0, 0.0), [false, true, false, false]),
        ((0.0, 10.0), [false, false, true, false]),
        ((0.0, -10.0), [false, false, false, true]),
        ((10.0, 9.0), [true, false, true, false]),
        ((-3.0, -20.0), [false, true, false, true]),
        ((0.0, 0.0), [false, false, false, false]),
    ];
    for ((x, y), expect) in cases {
        let p = at(x, y);
        let got: Vec<bool> = ms.iter().map(|m| in_half_space(m, &g, p.x, p.y)).collect();
        assert_eq!(got, expect, "({x}, {y})");
    }
}

#[test]
fn homographies_json_round_trips() {
    let r = rig();
    let geo = RigGeometry::new(&r, Some((256, 512))).unwrap();
    let v: serde_json::Value = serde_json::from_str(&geo.homographies_json()).unwrap();
    let cams = v["cameras"].as_object().unwrap();
    assert_eq!(cams.len(), 4);
    for (k, m) in geo.cameras.iter().enumerate() {
        for (key, mat) in [
            ("image_to_bev", &geo.image_to_bev[k]),
            ("bev_to_camera_normalized", &geo.bev_to_camera_normalized[k]),
        ] {
            let rr = rows(mat);
            for i in 0..3 {
                for j in 0..3 {
                    // serde_json's default parser may be one ulp off the printed shortest form.
                    let got = cams[&m.name][key][i][j].as_f64().unwrap();
                    assert!(
                        (got - rr[i][j]).abs() <= 1e-15 * rr[i][j].abs(),
                        "{} {key}",
                        m.name
                    );
                }
            }
        }
    }
    // Row-major, not glam's column-major: the front H_norm's depth term is row 2, column 0.
    assert!(
        cams["front"]["bev_to_camera_normalized"][2][0]
            .as_f64()
            .unwrap()
            > 1.0
    );
    // Default size = native drone size.
    let native = RigGeometry::new(&r, None).unwrap();
    assert_eq!(native.size, (604, 964));
}

#[test]
fn crop_resize_to_network_grid() {
    let cr = CropResize::new(604, 964, 256, 512).unwrap();
    assert_eq!((cr.row0, cr.crop_h, cr.col0, cr.crop_w), (61, 482, 0, 964));
    // src = off + floor((i + 0.5) * crop / out)
    assert_eq!(cr.src_rows[0], 61);
    assert_eq!(cr.src_rows[1], 61 + 2); // floor(1.5 * 482 / 256) = floor(2.82)
    assert_eq!(cr.src_rows[255], 61 + 481);
    assert_eq!(cr.src_cols[1], 2);
    assert_eq!(cr.src_cols[511], 963);
    // A 4x6 image -> 2x2: crop to 3 rows? no: aspect 1 -> crop columns 6 -> 4 from col 1.
    let src: Vec<u8> = (0..24).collect();
    let cr = CropResize::new(4, 6, 2, 2).unwrap();
    assert_eq!((cr.row0, cr.crop_h, cr.col0, cr.crop_w), (0, 4, 1, 4));
    assert_eq!(
        cr.apply(&src).unwrap(),
        vec![6 + 1 + 1, 6 + 1 + 3, 18 + 2, 18 + 4]
    );
    assert!(cr.apply(&src[..10]).is_err());
    let mut rgb = Vec::new();
    let src3: Vec<u8> = (0..72).map(|v| v as u8).collect();
    cr.apply_interleaved(&src3, 3, &mut rgb).unwrap();
    assert_eq!(&rgb[0..3], &[24, 25, 26]);
}

// ---- rig errors ----

fn temp_rig(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bevrt_geom_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["front", "rear", "left", "right", "drone"] {
        std::fs::copy(
            Rig::default_dir().join(format!("{f}.yaml")),
            dir.join(format!("{f}.yaml")),
        )
        .unwrap();
    }
    dir
}

fn edit(path: &Path, key: &str, value: Option<&str>) {
    let text = std::fs::read_to_string(path).unwrap();
    let out: Vec<String> = text
        .lines()
        .filter_map(|l| match l.split_once(':') {
            Some((k, _)) if k.trim() == key => value.map(|v| format!("{key}: {v}")),
            _ => Some(l.to_string()),
        })
        .collect();
    std::fs::write(path, out.join("\n")).unwrap();
}

fn load_err(dir: &Path) -> String {
    Rig::load(dir).unwrap_err().to_string()
}

#[test]
fn rig_missing_file_names_it() {
    let d = temp_rig("missing");
    std::fs::remove_file(d.join("rear.yaml")).unwrap();
    let e = load_err(&d);
    assert!(e.contains("rear.yaml"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn rig_missing_key_names_file_and_key() {
    let d = temp_rig("key");
    edit(&d.join("left.yaml"), "pitch", None);
    let e = load_err(&d);
    assert!(
        e.contains("left.yaml") && e.contains("`pitch`") && e.contains("missing"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn rig_non_numeric_and_non_finite_values() {
    for (v, word) in [
        ("abc", "number"),
        (".nan", "finite"),
        ("inf", "finite"),
        ("-.inf", "finite"),
        ("1e999", "finite"),
        ("", "value"),
    ] {
        let d = temp_rig("num");
        edit(&d.join("right.yaml"), "XCam", Some(v));
        let e = load_err(&d);
        assert!(
            e.contains("right.yaml") && e.contains("`XCam`") && e.contains(word),
            "{v}: {e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}

#[test]
fn rig_degenerate_camera_names_file_and_key() {
    let d = temp_rig("degenerate");
    edit(&d.join("front.yaml"), "ZCam", Some("0.0"));
    let e = load_err(&d);
    assert!(
        e.contains("front.yaml") && e.contains("`ZCam`") && e.contains("singular"),
        "{e}"
    );
    edit(&d.join("front.yaml"), "ZCam", Some("1.4"));
    edit(&d.join("front.yaml"), "fx", Some("0"));
    let e = load_err(&d);
    assert!(e.contains("front.yaml") && e.contains("`fx`"), "{e}");
    edit(&d.join("front.yaml"), "fx", Some("278.283"));
    edit(&d.join("drone.yaml"), "ZCam", Some("-1"));
    let e = load_err(&d);
    assert!(e.contains("drone.yaml") && e.contains("`ZCam`"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn rig_extra_cameras_sorted_after_the_standard_four() {
    let d = temp_rig("extra");
    for n in ["zeta", "alpha"] {
        std::fs::copy(d.join("front.yaml"), d.join(format!("{n}.yaml"))).unwrap();
    }
    std::fs::write(d.join("notes.txt"), "not a camera").unwrap();
    let r = Rig::load(&d).unwrap();
    let names: Vec<&str> = r.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["front", "rear", "left", "right", "alpha", "zeta"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn image_to_bev_error_names_the_camera() {
    let r = rig();
    let g = BevGrid::from_drone(&r.drone);
    let p = CameraParams {
        name: "ground_cam".into(),
        z_cam: 0.0,
        ..r.cameras[0].clone()
    };
    let e = image_to_bev(&CameraModel::new(&p), &g)
        .unwrap_err()
        .to_string();
    assert!(e.contains("ground_cam") && e.contains("singular"), "{e}");
}

#[test]
fn parse_with_comments_and_quotes() {
    let text = "# front camera\nfx: 1.0 # focal\nfy: '2.0'\npx: \"3\"\npy: 4\nyaw: 0\npitch: 0\nroll: 0\nXCam: 1\nYCam: 2\nZCam: 3\nextra: ignored\n";
    let p = CameraParams::parse(text, Path::new("mem.yaml"), "front").unwrap();
    assert_eq!((p.fx, p.fy, p.px, p.py, p.z_cam), (1.0, 2.0, 3.0, 4.0, 3.0));
    let e = CameraParams::parse("fx: 1\nfx: 2\n", Path::new("dup.yaml"), "x")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dup.yaml") && e.contains("`fx`") && e.contains("twice"),
        "{e}"
    );
}

/// Issue 18: every key of every file, NaN and infinities refused naming file and key; zero
/// refused exactly where it makes no sense (focal lengths, principal point, heights), accepted
/// elsewhere (angles, horizontal positions).
#[test]
fn rig_nan_inf_and_zero_name_file_and_key() {
    let d = temp_rig("nan_inf_zero");
    for file in ["front", "rear", "left", "right", "drone"] {
        let path = d.join(format!("{file}.yaml"));
        let original = std::fs::read_to_string(&path).unwrap();
        for key in bevrt::bev::rig::KEYS {
            for bad in [".nan", "NaN", ".inf", "-.Inf", "1e400"] {
                edit(&path, key, Some(bad));
                let e = load_err(&d);
                assert!(
                    e.contains(&format!("{file}.yaml"))
                        && e.contains(&format!("`{key}`"))
                        && e.contains("finite"),
                    "{file}.yaml {key}: {bad}: {e}"
                );
                std::fs::write(&path, &original).unwrap();
            }
            edit(&path, key, Some("0"));
            let must_not_be_zero = matches!(key, "fx" | "fy" | "px" | "py" | "ZCam");
            match Rig::load(&d) {
                Ok(_) => assert!(!must_not_be_zero, "{file}.yaml {key} = 0 accepted"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(must_not_be_zero, "{file}.yaml {key} = 0 refused: {e}");
                    assert!(
                        e.contains(&format!("{file}.yaml")) && e.contains(&format!("`{key}`")),
                        "{file}.yaml {key} = 0: {e}"
                    );
                }
            }
            std::fs::write(&path, &original).unwrap();
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finite, positive values that still break the geometry: an image that rounds to 0 pixels, a
/// subnormal focal length, a BEV extent or a position beyond 1,000 km, absurd pixel values.
#[test]
fn rig_values_that_overflow_name_file_and_key() {
    let d = temp_rig("overflow");
    for (file, key, value, word) in [
        ("left", "px", "0.2", "0 pixels wide"),
        ("drone", "py", "0.1", "0 pixels high"),
        ("rear", "fy", "1e-310", "too small"),
        ("drone", "fx", "1e-300", "BEV extent"),
        ("front", "XCam", "1e300", "out of range"),
        ("drone", "ZCam", "2e6", "out of range"),
        ("right", "fx", "1e306", "out of range"),
    ] {
        let path = d.join(format!("{file}.yaml"));
        let original = std::fs::read_to_string(&path).unwrap();
        edit(&path, key, Some(value));
        let e = load_err(&d);
        assert!(
            e.contains(&format!("{file}.yaml"))
                && e.contains(&format!("`{key}`"))
                && e.contains(word),
            "{file}.yaml {key} = {value}: {e}"
        );
        std::fs::write(&path, &original).unwrap();
    }
    std::fs::remove_dir_all(&d).unwrap();
}
