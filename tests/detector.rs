//! The detector service with YOLO as a process on the real bus: a model the test builds (ONNX,
//! made by the `onnx` package from PyPI) finds its box in frames the test publishes, and a
//! broken model stops the service at start with the config exit code and the reason.

use std::process::Command;
use std::time::Duration;

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{recv_timeout, FramePublisher, Transport};
use trackdrop_messages::{topics, FrameHeader, Header, PixelEncoding};

fn yolo_config(dir: &std::path::Path, model: &std::path::Path) -> std::path::PathBuf {
    let config = dir.join("detector.toml");
    std::fs::write(
        &config,
        format!(
            "kind = \"yolo\"\n[yolo]\nmodel = \"{}\"\ninput_px = 64\nscore_threshold = 0.5\nclasses = [0]\n",
            model.display()
        ),
    )
    .unwrap();
    config
}

#[test]
fn a_yolo_detector_service_finds_the_models_box_in_published_frames() {
    let _serial = serial();
    let vehicle = unique_vehicle("yolo");
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("tiny.onnx");
    let built = Command::new(python())
        .arg(peer_script("tiny_yolo.py"))
        .arg(&model)
        .status()
        .unwrap();
    assert!(built.success());
    let config = yolo_config(dir.path(), &model);

    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let (w, h) = (128u32, 96u32);
    let mut frames = bus
        .frame_publisher(topics::CAMERA_FRAME, (w * h * 3) as usize)
        .unwrap();
    let mut detections = bus.subscriber(topics::DETECTIONS).unwrap();
    let _detector = service("trackdrop-detector", &vehicle, Some(&config));

    // A red frame (BGR 0, 0, 255) until the detector answers one.
    let found = wait_for(GIVE_UP, || {
        let header = FrameHeader::packed(
            Header {
                stamp_ns: 42,
                ..Default::default()
            },
            w,
            h,
            PixelEncoding::Bgr8,
        );
        frames
            .publish_with(header, |_, pixels| {
                for px in pixels.chunks_exact_mut(3) {
                    px.copy_from_slice(&[0, 0, 255]);
                }
            })
            .unwrap();
        recv_timeout(&bus, &mut detections, Duration::from_millis(200)).unwrap()
    })
    .expect("detections from the YOLO service");
    assert_eq!(
        found.header.stamp_ns, 42,
        "stamped with the frame's capture time"
    );
    // Class 1 (anchor 2) is filtered out by `classes = [0]`; anchor 1 went to NMS.
    let boxes: Vec<_> = found.detections.iter().collect();
    assert_eq!(boxes.len(), 1, "{boxes:?}");
    assert_eq!(boxes[0].class_id, 0);
    assert_eq!(boxes[0].centre_px, [63.5, 47.5]);
}

#[test]
fn a_broken_yolo_model_stops_the_service_with_the_config_code_and_the_reason() {
    let _serial = serial();
    let vehicle = unique_vehicle("yolo-broken");
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("broken.onnx");
    std::fs::write(&model, b"not a protobuf").unwrap();
    let config = yolo_config(dir.path(), &model);
    let output = Command::new(bin("trackdrop-detector"))
        .args(["--vehicle", &vehicle, "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(78));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("broken.onnx cannot be read"), "{stderr}");
    std::fs::remove_file(&model).unwrap();
    let output = Command::new(bin("trackdrop-detector"))
        .arg("--check")
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&output.stderr).contains("does not exist"));
}
