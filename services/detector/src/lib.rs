//! The detector service: every frame on `camera/frame` is read in place (the pixels stay in
//! shared memory; OpenCV gets a view of them), run through the configured detector, and its
//! boxes published on `detector/detections` with the frame's capture time. The detector is the
//! colour blob one or YOLO through OpenCV DNN, whose model is loaded (and tried) at start.

use std::time::Duration;

use opencv::core::Mat;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trackdrop_bus::{FrameSubscriber, Transport};
use trackdrop_messages::{topics, Detection, Detections, FrameHeader, PixelEncoding, ServiceState};
use trackdrop_perception::{Blob, ColourDetector, DetectError, Detector, YoloConfig, YoloDetector};
use trackdrop_runtime::{ConfigError, RunError, ServiceConfig, ServiceNode};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    pub kind: DetectorKind,
    pub colour: ColourDetector,
    pub yolo: YoloConfig,
    /// Boxes below this confidence are not published.
    pub min_confidence: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectorKind {
    #[default]
    Colour,
    Yolo,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            kind: DetectorKind::Colour,
            colour: ColourDetector::default(),
            yolo: YoloConfig::default(),
            min_confidence: 0.2,
        }
    }
}

impl ServiceConfig for DetectorConfig {
    fn validate(&self) -> Result<(), String> {
        match self.kind {
            DetectorKind::Colour => self.colour.validate().map_err(|e| format!("colour: {e}"))?,
            DetectorKind::Yolo => self.yolo.validate().map_err(|e| format!("yolo: {e}"))?,
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(format!(
                "min_confidence = {} is outside 0..1",
                self.min_confidence
            ));
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
enum FrameRejected {
    #[error("only packed BGR8 frames are supported, got {0:?} with stride {1}")]
    Unsupported(PixelEncoding, u32),
    #[error(transparent)]
    Detect(#[from] DetectError),
}

impl DetectorConfig {
    /// The configured detector; a YOLO model that is missing or does not load is a config error.
    pub fn detector(&self) -> Result<Detector, ConfigError> {
        Ok(match self.kind {
            DetectorKind::Colour => Detector::Colour(self.colour.clone()),
            DetectorKind::Yolo => {
                Detector::Yolo(Box::new(YoloDetector::load(&self.yolo).map_err(|e| {
                    ConfigError::Invalid {
                        path: None,
                        message: e.to_string(),
                    }
                })?))
            }
        })
    }
}

/// The detections of one frame, run on a view of its pixels.
fn detect(
    detector: &mut Detector,
    config: &DetectorConfig,
    header: &FrameHeader,
    pixels: &[u8],
) -> Result<Detections, FrameRejected> {
    let packed = header.width_px * 3;
    if header.encoding != PixelEncoding::Bgr8 || header.stride_bytes != packed {
        return Err(FrameRejected::Unsupported(
            header.encoding,
            header.stride_bytes,
        ));
    }
    let flat = Mat::new_rows_cols_with_data::<u8>(header.height_px as i32, packed as i32, pixels)
        .map_err(DetectError::from)?;
    let image = flat
        .reshape(3, header.height_px as i32)
        .map_err(DetectError::from)?;
    let blobs = detector.detect(&image)?;
    let mut out = Detections {
        frame_seq: header.header.seq,
        image_width_px: header.width_px,
        image_height_px: header.height_px,
        ..Default::default()
    };
    keep_best(&mut out, &blobs, config.min_confidence);
    Ok(out)
}

/// Puts the boxes at or above `min_confidence` into `out`, as many as it holds (detectors
/// return their best first).
pub fn keep_best(out: &mut Detections, blobs: &[Blob], min_confidence: f32) {
    for b in blobs.iter().filter(|b| b.confidence >= min_confidence) {
        let detection = Detection {
            min_px: b.min_px,
            max_px: b.max_px,
            centre_px: b.centre_px,
            confidence: b.confidence,
            class_id: b.class_id,
        };
        if out.detections.push(detection).is_err() {
            break;
        }
    }
}

pub fn run<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &DetectorConfig,
) -> Result<(), RunError> {
    let mut detector = config.detector()?;
    let mut frames = node.bus().frame_subscriber(topics::CAMERA_FRAME)?;
    let mut detections = node.outbox(topics::DETECTIONS)?;
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        loop {
            let result = frames.try_recv_with(|header, pixels| {
                (
                    header.header.stamp_ns,
                    detect(&mut detector, config, header, pixels),
                )
            });
            match result {
                Ok(Some((stamp_ns, Ok(found)))) => {
                    node.counters().received();
                    detections.publish(stamp_ns, found)?;
                }
                Ok(Some((_, Err(e)))) => node.counters().reject(&e),
                Ok(None) => break,
                Err(e) if e.is_bad_message() => node.counters().reject(&e),
                Err(e) => return Err(e.into()),
            }
        }
        node.keep_alive()?;
        node.wait(&[frames.waker()], Duration::from_millis(100))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use trackdrop_messages::Header;

    use super::*;

    #[test]
    fn a_frame_view_is_detected_in_place_and_odd_frames_are_refused() {
        let (w, h) = (64u32, 48u32);
        let mut pixels = vec![100u8; (w * h * 3) as usize];
        for y in 20..26 {
            for x in 30..38 {
                let i = ((y * w + x) * 3) as usize;
                pixels[i..i + 3].copy_from_slice(&[20, 20, 230]);
            }
        }
        let header = FrameHeader::packed(
            Header {
                seq: 9,
                ..Default::default()
            },
            w,
            h,
            PixelEncoding::Bgr8,
        );
        let config = DetectorConfig::default();
        let mut detector = config.detector().unwrap();
        let found = detect(&mut detector, &config, &header, &pixels).unwrap();
        assert_eq!((found.frame_seq, found.detections.len()), (9, 1));
        let d = found.detections.iter().next().unwrap();
        assert_eq!(d.centre_px, [33.5, 22.5]);
        assert_eq!((d.min_px, d.max_px), ([29.5, 19.5], [37.5, 25.5]));
        let grey = FrameHeader::packed(Header::default(), w, h, PixelEncoding::Gray8);
        assert!(matches!(
            detect(&mut detector, &config, &grey, &pixels[..(w * h) as usize]),
            Err(FrameRejected::Unsupported(..))
        ));
    }
}
