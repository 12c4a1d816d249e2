//! Confusion matrix and IoU against hand-computed values.

use bevrt::bev::metrics::ConfusionMatrix;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn iou_hand_computed() {
    // pred:  0 0 1 1 2      label: 0 1 1 1 0
    // class 0: TP 1, FP 1 (pred 0 / label 1), FN 1 (label 0 / pred 2) -> 1/3
    // class 1: TP 2, FP 0, FN 1 -> 2/3;  class 2: TP 0, FP 1, FN 0 -> 0
    let mut m = ConfusionMatrix::new(3);
    m.add(&[0, 0, 1, 1, 2], &[0, 1, 1, 1, 0]).unwrap();
    assert_eq!(m.tp_fp_fn(0), (1, 1, 1));
    assert_eq!(m.tp_fp_fn(1), (2, 0, 1));
    assert_eq!(m.tp_fp_fn(2), (0, 1, 0));
    let iou = m.iou();
    assert!(
        close(iou[0], 100.0 / 3.0) && close(iou[1], 200.0 / 3.0) && close(iou[2], 0.0),
        "{iou:?}"
    );
    assert!(close(m.miou(), 100.0 / 3.0));
    assert!(close(m.pixel_accuracy(), 60.0));
    assert_eq!(m.total(), 5);
}

#[test]
fn sums_over_frames_not_mean_of_frames() {
    let mut m = ConfusionMatrix::new(2);
    m.add(&[0, 0, 0, 0], &[0, 0, 0, 0]).unwrap(); // frame 1: class 0 perfect
    m.add(&[1, 0], &[0, 0]).unwrap(); // frame 2
                                      // class 0: TP 5, FN 1 -> 5/6; class 1: TP 0, FP 1 -> 0
    let iou = m.iou();
    assert!(close(iou[0], 500.0 / 6.0) && close(iou[1], 0.0));
    let mut other = ConfusionMatrix::new(2);
    other.add(&[1], &[1]).unwrap();
    m.merge(&other).unwrap();
    assert!(close(m.iou()[1], 50.0));
    assert!(m.merge(&ConfusionMatrix::new(3)).is_err());
}

#[test]
fn absent_classes_are_nan_and_excluded_from_the_mean() {
    let mut m = ConfusionMatrix::new(4);
    m.add(&[0, 1, 1], &[0, 1, 0]).unwrap();
    let iou = m.iou();
    assert!(close(iou[0], 50.0) && close(iou[1], 50.0));
    assert!(iou[2].is_nan() && iou[3].is_nan());
    assert!(close(m.miou(), 50.0));
    assert!(ConfusionMatrix::new(3).miou().is_nan());
}

#[test]
fn unknown_labels_skipped_and_bad_input_rejected() {
    let mut m = ConfusionMatrix::new(3);
    m.add(&[0, 2, 1], &[0, 255, 1]).unwrap();
    assert_eq!((m.total(), m.ignored), (2, 1));
    assert!(close(m.miou(), 100.0));
    assert!(m.add(&[0, 1], &[0]).is_err());
    assert!(m.add(&[3], &[0]).is_err());
    assert!(m.add(&[0], &[7]).is_err());
}
