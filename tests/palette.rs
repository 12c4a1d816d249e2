//! Palette loading, colour <-> class, one-hot encoding, against hand-computed values.

use bevrt::bev::palette::{Palette, INVALID_CLASS_COLOUR, UNKNOWN};
use std::path::Path;

#[test]
fn shipped_palettes_load() {
    let inp = Palette::input_default().unwrap();
    let bev = Palette::bev_default().unwrap();
    assert_eq!(inp.num_classes(), 10);
    assert_eq!(bev.num_classes(), 10);
    let names = [
        "road",
        "sidewalk",
        "person",
        "car",
        "truck",
        "bus",
        "two-wheeler",
        "obstacle",
        "vegetation",
    ];
    for (i, n) in names.iter().enumerate() {
        assert_eq!(inp.class_name(i), Some(*n));
        assert_eq!(bev.class_name(i), Some(*n));
    }
    assert_eq!(inp.class_name(9), Some("sky"));
    assert_eq!(bev.class_name(9), Some("occluded"));
    assert_eq!(bev.class_index("occluded"), Some(9));
    assert_eq!(inp.class_name(10), None);
}

#[test]
fn colours_to_classes_and_back() {
    let inp = Palette::input_default().unwrap();
    let bev = Palette::bev_default().unwrap();
    assert_eq!(inp.class_of([128, 64, 128]), Some(0));
    assert_eq!(inp.class_of([250, 170, 160]), Some(1)); // parking -> sidewalk
    assert_eq!(inp.class_of([0, 0, 110]), Some(3)); // trailer -> car
    assert_eq!(inp.class_of([0, 0, 0]), Some(7));
    assert_eq!(inp.class_of([70, 130, 180]), Some(9)); // sky
    assert_eq!(bev.class_of([70, 130, 180]), Some(7)); // sky folds into obstacle
    assert_eq!(bev.class_of([150, 150, 150]), Some(9));
    assert_eq!(inp.class_of([150, 150, 150]), None);
    assert_eq!(inp.class_of([1, 2, 3]), None);
    // The first colour listed is the output colour.
    assert_eq!(bev.colour_of(1), Some([244, 35, 232]));
    assert_eq!(bev.colour_of(7), Some([0, 0, 0]));
    assert_eq!(bev.colour_of(6), Some([220, 20, 60]));
    assert_eq!(bev.colours(6).len(), 3);
    assert_eq!(bev.colour_of(10), None);
}

#[test]
fn input_to_bev_class_map() {
    let inp = Palette::input_default().unwrap();
    let bev = Palette::bev_default().unwrap();
    assert_eq!(
        inp.class_map_to(&bev).unwrap(),
        vec![0, 1, 2, 3, 4, 5, 6, 7, 8, 7]
    );
    // The BEV "occluded" grey is in no input class.
    let e = bev.class_map_to(&inp).unwrap_err().to_string();
    assert!(e.contains("occluded"), "{e}");
}

#[test]
fn encode_classes_and_one_hot() {
    let inp = Palette::input_default().unwrap();
    // 2 x 3 image: road, unknown, black (obstacle) / terrain, sky, parking.
    let rgb: Vec<u8> = [
        [128, 64, 128],
        [9, 9, 9],
        [0, 0, 0],
        [152, 251, 152],
        [70, 130, 180],
        [250, 170, 160],
    ]
    .concat();
    let mut classes = Vec::new();
    assert_eq!(inp.encode_classes(&rgb, &mut classes).unwrap(), 1);
    assert_eq!(classes, vec![0, UNKNOWN, 7, 8, 9, 1]);
    let mut oh = vec![7.0f32; 10 * 6];
    assert_eq!(inp.encode_one_hot(&rgb, &mut oh).unwrap(), 1);
    for c in 0..10 {
        for p in 0..6 {
            let want = if classes[p] as usize == c { 1.0 } else { 0.0 };
            assert_eq!(oh[c * 6 + p], want, "class {c} pixel {p}");
        }
    }
    // The unknown pixel is all zeros.
    assert!((0..10).all(|c| oh[c * 6 + 1] == 0.0));
    assert!(inp.encode_one_hot(&rgb, &mut vec![0.0; 59]).is_err());
    assert!(inp.encode_classes(&rgb[..5], &mut classes).is_err());
}

#[test]
fn decode_class_map() {
    let bev = Palette::bev_default().unwrap();
    let mut rgb = Vec::new();
    bev.decode(&[0, 9, 7, UNKNOWN, 12], &mut rgb);
    assert_eq!(
        rgb,
        [
            [128, 64, 128],
            [150, 150, 150],
            [0, 0, 0],
            INVALID_CLASS_COLOUR,
            INVALID_CLASS_COLOUR
        ]
        .concat()
    );
    // Decode then encode is the identity on valid classes.
    let classes: Vec<u8> = (0..10).collect();
    bev.decode(&classes, &mut rgb);
    let mut back = Vec::new();
    assert_eq!(bev.encode_classes(&rgb, &mut back).unwrap(), 0);
    assert_eq!(back, classes);
}

#[test]
fn bad_palettes_name_file_and_line() {
    let f = Path::new("mem.csv");
    let cases = [
        ("0,road,1,2\n", "line 1"),
        ("# c\n0,road,1,2,300,x\n", "line 2"),
        ("0,road,1,2,3\n1,car,1,2,3\n", "already belongs"),
        ("0,road,1,2,3\n0,car,4,5,6\n", "index 0"),
        ("0,road,1,2,3\n2,car,4,5,6\n", "index 1 is missing"),
        ("x,road,1,2,3\n", "not a non-negative integer"),
        ("# only comments\n", "no classes"),
    ];
    for (text, want) in cases {
        let e = Palette::parse(text, f).unwrap_err().to_string();
        assert!(e.contains("mem.csv") && e.contains(want), "{text:?}: {e}");
    }
    let e = Palette::load(Path::new("/nonexistent/p.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/p.csv"), "{e}");
}

/// Nearest palette colour by brute force: (class, squared distance), the lower class on ties.
fn brute_nearest(p: &Palette, c: [u8; 3]) -> (u8, u32) {
    let mut best = (UNKNOWN, u32::MAX);
    for class in 0..p.num_classes() {
        for q in p.colours(class) {
            let d: u32 = (0..3)
                .map(|k| (c[k] as i32 - q[k] as i32).pow(2) as u32)
                .sum();
            if d < best.1 {
                best = (class as u8, d);
            }
        }
    }
    best
}

/// Issue 18: colours a little off the palette (JPEG, resampling) take the class of the nearest
/// palette colour within the tolerance, counted apart; the table equals a brute-force search.
#[test]
fn tolerance_maps_to_the_nearest_colour_and_counts() {
    for p in [
        Palette::input_default().unwrap(),
        Palette::bev_default().unwrap(),
    ] {
        let tol = 32.0;
        let near = p.clone().with_tolerance(tol).unwrap();
        assert_eq!(near.tolerance(), tol);
        // Colours around every palette colour and spread over the cube (a fixed LCG).
        let mut colours = Vec::new();
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 33) as u32
        };
        for class in 0..p.num_classes() {
            for q in p.colours(class) {
                for _ in 0..200 {
                    let j = |v: u8, r: u32| (v as i32 + (r % 61) as i32 - 30).clamp(0, 255) as u8;
                    colours.push([j(q[0], next()), j(q[1], next()), j(q[2], next())]);
                }
            }
        }
        for _ in 0..20000 {
            let r = next();
            colours.push([r as u8, (r >> 8) as u8, (r >> 16) as u8]);
        }
        let rgb: Vec<u8> = colours.iter().flatten().copied().collect();
        let mut got = Vec::new();
        let counts = near.encode_classes_counted(&rgb, &mut got).unwrap();
        let (mut unknown, mut snapped) = (0, 0);
        for (c, &g) in colours.iter().zip(&got) {
            let (class, d) = brute_nearest(&p, *c);
            let want = if d as f64 <= tol * tol {
                class
            } else {
                UNKNOWN
            };
            assert_eq!(g, want, "{c:?} (nearest {class} at distance² {d})");
            unknown += (want == UNKNOWN) as usize;
            snapped += (want != UNKNOWN && d > 0) as usize;
        }
        assert!(snapped > 1000 && unknown > 1000, "{snapped} {unknown}");
        assert_eq!((counts.unknown, counts.snapped), (unknown, snapped));
        // Exact matching is unchanged, and is what a palette without tolerance does.
        let exact = p.encode_classes_counted(&rgb, &mut got).unwrap();
        assert_eq!(exact.snapped, 0);
        for (c, &g) in colours.iter().zip(&got) {
            assert_eq!(g, p.class_of(*c).unwrap_or(UNKNOWN));
        }
        assert_eq!(near.clone().with_tolerance(0.0).unwrap().tolerance(), 0.0);
    }
    // A tie between car (0, 0, 110) and bus (0, 0, 90): the lower class index.
    let p = Palette::input_default()
        .unwrap()
        .with_tolerance(32.0)
        .unwrap();
    let mut out = Vec::new();
    p.encode_classes_counted(&[0, 0, 100, 0, 0, 98], &mut out)
        .unwrap();
    assert_eq!(out, [3, 5]);
    for bad in [f64::NAN, -1.0, 129.0, f64::INFINITY] {
        let e = Palette::input_default()
            .unwrap()
            .with_tolerance(bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("palette tolerance"), "{bad}: {e}");
    }
}
