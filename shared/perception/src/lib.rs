//! Finding the target in a frame. A detector takes a BGR image and returns pixel boxes with a
//! confidence; the detector service wraps one around the camera topic.

mod colour;
pub mod frame;
mod yolo;

use opencv::core::ToInputArray;
use opencv::prelude::MatTraitConst;

pub use colour::{ColourDetector, HsvRange};
pub use yolo::{
    decode, suppress, Candidate, Layout, Letterbox, YoloConfig, YoloDetector, YoloError,
};

/// The detectors a detector service can run.
pub enum Detector {
    Colour(ColourDetector),
    Yolo(Box<YoloDetector>),
}

impl Detector {
    /// The boxes of a BGR frame, best first.
    pub fn detect(
        &mut self,
        bgr: &(impl MatTraitConst + ToInputArray),
    ) -> Result<Vec<Blob>, DetectError> {
        match self {
            Detector::Colour(colour) => colour.detect(bgr),
            Detector::Yolo(yolo) => yolo.detect(bgr),
        }
    }
}

/// A box in pixels (x right, y down) with its centroid, which is what the geolocator casts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    pub min_px: [f32; 2],
    pub max_px: [f32; 2],
    pub centre_px: [f32; 2],
    pub area_px: f32,
    pub confidence: f32,
    /// The detector's class (0 for the colour detector).
    pub class_id: u32,
}

#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("expected an 8-bit 3-channel BGR image, got OpenCV type {0}")]
    NotBgr(i32),
    #[error(transparent)]
    Yolo(#[from] YoloError),
}
