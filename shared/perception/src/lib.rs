//! Finding the target in a frame. A detector takes a BGR image and returns pixel boxes with a
//! confidence; the detector service wraps one around the camera topic.

mod colour;

pub use colour::{ColourDetector, HsvRange};

/// A box in pixels (x right, y down) with its centroid, which is what the geolocator casts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    pub min_px: [f32; 2],
    pub max_px: [f32; 2],
    pub centre_px: [f32; 2],
    pub area_px: f32,
    pub confidence: f32,
}

#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("expected an 8-bit 3-channel BGR image, got OpenCV type {0}")]
    NotBgr(i32),
}
