//! Issue 6: the runtime's argmax of the shipped network agrees with onnxruntime's on >= 99.9 %
//! of cells, on the committed sample frames. The reference maps come from
//! training/make_argmax_fixture.py (onnxruntime CPU, same crop/resize and one-hot).

use std::path::Path;

use bevrt::bev::geometry::CropResize;
use bevrt::bev::imageio::read_rgb8;
use bevrt::bev::{Palette, Rig};
use bevrt::pipeline::network::BevNetwork;

#[test]
fn shipped_network_argmax_matches_onnxruntime() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rig = Rig::load(&Rig::default_dir()).expect("rig");
    let mut net = BevNetwork::load(&root.join("weights/bev_unetxst.onnx"), &rig).expect("model");
    let (h, w) = net.size;
    let (ih, iw) = net.input_size;
    let pal = Palette::input_default().expect("palette");
    let fixtures = root.join("tests/fixtures/shipped_argmax");
    let mut names: Vec<_> = std::fs::read_dir(&fixtures)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    assert!(names.len() >= 4, "reference maps in {}", fixtures.display());
    let (mut agree, mut total) = (0usize, 0usize);
    let mut logits = Vec::new();
    for npy in &names {
        let stem = npy.file_stem().unwrap().to_str().unwrap();
        let mut one_hot = vec![0f32; 4 * 10 * ih * iw];
        for (k, cam) in ["front", "rear", "left", "right"].iter().enumerate() {
            let img = read_rgb8(
                &root
                    .join("examples/data")
                    .join(cam)
                    .join(format!("{stem}.png")),
            )
            .unwrap();
            let mut classes = Vec::new();
            let unknown = pal.encode_classes(&img.data, &mut classes).unwrap();
            assert_eq!(
                unknown, 0,
                "{cam}/{stem}: sample frames use palette colours only"
            );
            let cr = CropResize::new(img.height, img.width, ih, iw).unwrap();
            for (i, &c) in cr.apply(&classes).unwrap().iter().enumerate() {
                one_hot[(k * 10 + c as usize) * ih * iw + i] = 1.0;
            }
        }
        net.run(&one_hot, &mut logits).unwrap();
        let bytes = std::fs::read(npy).unwrap();
        let reference: Vec<u8> = npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap();
        assert_eq!(reference.len(), h * w, "{}", npy.display());
        for (i, &r) in reference.iter().enumerate() {
            let mut best = 0;
            for c in 1..10 {
                if logits[c * h * w + i] > logits[best * h * w + i] {
                    best = c;
                }
            }
            agree += (best == r as usize) as usize;
            total += 1;
        }
    }
    let share = agree as f64 / total as f64;
    println!(
        "argmax agrees with onnxruntime on {agree} of {total} cells ({:.4} %)",
        share * 100.0
    );
    assert!(
        share >= 0.999,
        "argmax agrees on {:.4} % of {total} cells",
        share * 100.0
    );
}
