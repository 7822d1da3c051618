use std::path::Path;
use std::process::Command;

use opencv::core::{Mat, Scalar, CV_8UC3};

use super::*;

fn config() -> YoloConfig {
    YoloConfig {
        model: "unused.onnx".into(),
        score_threshold: 0.3,
        ..Default::default()
    }
}

/// A YOLOv8 tensor [4 + classes, anchors] from per-anchor (box, scores).
fn v8(anchors: &[([f32; 4], Vec<f32>)]) -> (Vec<f32>, [usize; 2]) {
    let rows = 4 + anchors[0].1.len();
    let mut out = vec![0.0; rows * anchors.len()];
    for (a, (b, scores)) in anchors.iter().enumerate() {
        for (r, v) in b.iter().chain(scores).enumerate() {
            out[r * anchors.len() + a] = *v;
        }
    }
    (out, [rows, anchors.len()])
}

#[test]
fn a_v8_tensor_decodes_to_the_best_class_per_anchor_above_the_threshold() {
    let (out, dims) = v8(&[
        ([100.0, 50.0, 20.0, 10.0], vec![0.1, 0.9]),
        ([10.0, 10.0, 4.0, 4.0], vec![0.2, 0.1]),
        ([f32::NAN, 10.0, 4.0, 4.0], vec![0.9, 0.1]),
        ([30.0, 30.0, 0.0, 4.0], vec![0.9, 0.1]),
    ]);
    // Four anchors are fewer than six attributes: the shape alone would say v5.
    let v8_config = YoloConfig {
        layout: Layout::V8,
        ..config()
    };
    let found = decode(&out, dims, &v8_config).unwrap();
    assert_eq!(
        found,
        vec![Candidate {
            centre_px: [100.0, 50.0],
            size_px: [20.0, 10.0],
            score: 0.9,
            class_id: 1
        }]
    );
    let only_class_0 = YoloConfig {
        classes: vec![0],
        ..v8_config
    };
    assert!(decode(&out, dims, &only_class_0).unwrap().is_empty());
}

#[test]
fn a_v5_tensor_scores_objectness_times_class() {
    // [anchors, 5 + classes]: cx, cy, w, h, objectness, class scores.
    let out = [
        [60.0, 40.0, 8.0, 6.0, 0.5, 0.9, 0.2],
        [60.0, 40.0, 8.0, 6.0, 0.2, 0.9, 0.2],
        [5.0, 5.0, 2.0, 2.0, 1.0, 0.1, 0.8],
    ];
    let flat: Vec<f32> = out.iter().flatten().copied().collect();
    let v5 = YoloConfig {
        layout: Layout::V5,
        ..config()
    };
    let found = decode(&flat, [3, 7], &v5).unwrap();
    let scores: Vec<(u32, f32)> = found.iter().map(|c| (c.class_id, c.score)).collect();
    assert_eq!(scores, vec![(0, 0.45), (1, 0.8)]);
    assert_eq!(found[0].centre_px, [60.0, 40.0]);
}

#[test]
fn the_layout_is_told_from_the_shape_of_real_exports() {
    // YOLOv8n: [84, 8400]; YOLOv5s: [25200, 85]. One confident anchor each.
    let mut v8 = vec![0.0f32; 84 * 8400];
    for (r, v) in [320.0, 240.0, 30.0, 20.0].iter().enumerate() {
        v8[r * 8400 + 7] = *v;
    }
    v8[(4 + 2) * 8400 + 7] = 0.8;
    let found = decode(&v8, [84, 8400], &config()).unwrap();
    assert_eq!((found.len(), found[0].class_id), (1, 2));
    let mut v5 = vec![0.0f32; 25200 * 85];
    v5[7 * 85..7 * 85 + 6].copy_from_slice(&[320.0, 240.0, 30.0, 20.0, 0.9, 0.9]);
    let found = decode(&v5, [25200, 85], &config()).unwrap();
    assert_eq!((found.len(), found[0].class_id), (1, 0));
    assert!(matches!(
        decode(&v5[..10], [25200, 85], &config()),
        Err(YoloError::Shape(_))
    ));
    assert!(matches!(
        decode(&[0.0; 12], [3, 4], &config()),
        Err(YoloError::Shape(_))
    ));
}

#[test]
fn suppression_keeps_the_best_of_overlapping_boxes_per_class() {
    let c = |x: f32, score: f32, class_id: u32| Candidate {
        centre_px: [x, 0.0],
        size_px: [10.0, 10.0],
        score,
        class_id,
    };
    // IoU of boxes 1 px apart: 90 / 110 = 0.82; 6 px apart: 40 / 160 = 0.25.
    let kept = suppress(
        vec![
            c(1.0, 0.7, 0),
            c(0.0, 0.9, 0),
            c(0.0, 0.5, 1),
            c(6.0, 0.6, 0),
        ],
        0.45,
        10,
    );
    assert_eq!(kept, vec![c(0.0, 0.9, 0), c(6.0, 0.6, 0), c(0.0, 0.5, 1)]);
    assert_eq!(
        suppress(vec![c(0.0, 0.9, 0), c(50.0, 0.8, 0)], 0.45, 1),
        vec![c(0.0, 0.9, 0)]
    );
    assert!((c(0.0, 1.0, 0).iou(&c(1.0, 1.0, 0)) - 90.0 / 110.0).abs() < 1e-6);
}

#[test]
fn the_letterbox_maps_network_pixels_back_onto_the_frame() {
    let vga = Letterbox::fit(640, 480, 320);
    assert_eq!(
        (vga.scale, vga.pad_px, vga.scaled_px),
        (0.5, [0, 40], [320, 240])
    );
    // The frame's pixel (10, 20) covers network pixels from (5, 50) to (5.5, 50.5).
    assert_eq!(vga.to_frame([5.25, 50.25]), [10.0, 20.0]);
    assert_eq!(vga.to_frame([0.0, 40.0]), [-0.5, -0.5]);
    let tall = Letterbox::fit(100, 200, 64);
    assert_eq!((tall.pad_px, tall.scaled_px), ([16, 0], [32, 64]));
}

fn tiny_model(dir: &Path) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = root.join(".venv/bin/python");
    assert!(
        python.is_file(),
        "run scripts/setup.sh first (it installs onnx)"
    );
    let path = dir.join("tiny.onnx");
    let status = Command::new(python)
        .arg(root.join("tests/peers/tiny_yolo.py"))
        .arg(&path)
        .status()
        .unwrap();
    assert!(status.success());
    path
}

#[test]
fn a_model_the_test_builds_loads_and_finds_its_box_through_the_letterbox() {
    let dir = tempfile::tempdir().unwrap();
    let yolo = YoloConfig {
        model: tiny_model(dir.path()),
        input_px: 64,
        score_threshold: 0.5,
        ..Default::default()
    };
    let mut detector = YoloDetector::load(&yolo).unwrap();
    // 128 x 96 scales by 0.5 into 64 x 48, padded 8 rows at the top: the model's box
    // (32, 32, 16, 8) is (64, 48, 32, 16) in the frame, edges at -0.5 from pixel centres.
    let red = Mat::new_rows_cols_with_default(96, 128, CV_8UC3, Scalar::new(0.0, 0.0, 255.0, 0.0))
        .unwrap();
    let found = detector.detect(&red).unwrap();
    assert_eq!(found.len(), 2, "{found:?}");
    let best = found[0];
    assert_eq!(best.class_id, 0);
    // The padding is grey 114: a quarter of the input is 114/255 red, the rest 1.
    assert!(
        (best.confidence - (0.75 + 0.25 * 114.0 / 255.0)).abs() < 1e-3,
        "{best:?}"
    );
    assert_eq!((best.min_px, best.max_px), ([47.5, 39.5], [79.5, 55.5]));
    assert_eq!(best.centre_px, [63.5, 47.5]);
    // The overlapping anchor 1 went to NMS; anchor 2 is class 1.
    assert_eq!(found[1].class_id, 1);
    let black = Mat::new_rows_cols_with_default(96, 128, CV_8UC3, Scalar::all(0.0)).unwrap();
    let found = detector.detect(&black).unwrap();
    assert_eq!(
        found.iter().map(|b| b.class_id).collect::<Vec<_>>(),
        vec![1]
    );
}

#[test]
fn a_missing_or_broken_model_is_a_clear_error_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let missing = YoloConfig {
        model: dir.path().join("none.onnx"),
        ..Default::default()
    };
    assert!(matches!(
        YoloDetector::load(&missing),
        Err(YoloError::Missing(_))
    ));
    let broken = dir.path().join("broken.onnx");
    std::fs::write(&broken, b"this is not a protobuf").unwrap();
    let error = YoloDetector::load(&YoloConfig {
        model: broken,
        ..Default::default()
    })
    .err()
    .expect("a broken model");
    assert!(matches!(error, YoloError::Malformed { .. }), "{error}");
    assert!(error.to_string().contains("broken.onnx"));
    assert!(YoloConfig::default()
        .validate()
        .unwrap_err()
        .to_string()
        .contains("not set"));
}
