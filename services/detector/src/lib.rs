//! The detector service: every frame on `camera/frame` is read in place (the pixels stay in
//! shared memory; OpenCV gets a view of them), run through the configured detector, and its
//! boxes published on `detector/detections` with the frame's capture time. The detector is the
//! colour blob one or YOLO through OpenCV DNN, whose model is loaded (and tried) at start.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use trackdrop_bus::{FrameSubscriber, Transport};
use trackdrop_messages::{topics, ServiceState};
use trackdrop_perception::frame::detect_frame;
use trackdrop_perception::{ColourDetector, Detector, YoloConfig, YoloDetector};
use trackdrop_runtime::{require, ConfigError, Invalid, RunError, ServiceConfig, ServiceNode};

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
    fn resolve(&mut self, base: &std::path::Path) {
        if !self.yolo.model.as_os_str().is_empty() {
            self.yolo.model = base.join(&self.yolo.model);
        }
    }

    fn validate(&self) -> Result<(), Invalid> {
        match self.kind {
            DetectorKind::Colour => self.colour.validate().map_err(|e| e.within("colour"))?,
            DetectorKind::Yolo => self.yolo.validate().map_err(|e| e.within("yolo"))?,
        }
        require(
            (0.0..=1.0).contains(&self.min_confidence),
            "min_confidence",
            self.min_confidence,
            "is outside 0..1",
        )
    }
}

impl DetectorConfig {
    /// The configured detector; a YOLO model that is missing or does not load is a config error.
    pub fn detector(&self) -> Result<Detector, ConfigError> {
        Ok(match self.kind {
            DetectorKind::Colour => Detector::Colour(self.colour.clone()),
            DetectorKind::Yolo => Detector::Yolo(Box::new(
                YoloDetector::load(&self.yolo).map_err(ConfigError::unusable)?,
            )),
        })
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
                    detect_frame(&mut detector, header, pixels, config.min_confidence),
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
