//! Camera frames: a [`FrameHeader`] travels as the user header of a dynamic byte slice that holds
//! the pixels, so a 640x480x3 frame is written once, in place, into shared memory.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, Header};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum PixelEncoding {
    /// 8-bit blue, green, red: OpenCV's native order.
    #[default]
    Bgr8,
    /// 8-bit grey.
    Gray8,
}

impl PixelEncoding {
    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            PixelEncoding::Bgr8 => 3,
            PixelEncoding::Gray8 => 1,
        }
    }
}

/// Describes the pixels that follow it. `header.stamp_ns` is the exposure (capture) time;
/// `published_ns` is when the frame went onto the bus, so the camera's own delay and the
/// pipeline's are told apart.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct FrameHeader {
    pub header: Header,
    pub width_px: u32,
    pub height_px: u32,
    /// Bytes from the start of one row to the next (at least width * bytes per pixel).
    pub stride_bytes: u32,
    pub encoding: PixelEncoding,
    pub published_ns: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Width, height or stride cannot describe an image.
    #[error(
        "frame geometry {width}x{height} with stride {stride} is not a valid {encoding:?} image"
    )]
    BadGeometry {
        width: u32,
        height: u32,
        stride: u32,
        encoding: PixelEncoding,
    },
    /// The pixel payload is not as long as the header says.
    #[error("frame payload is {actual} bytes, its header needs {expected}")]
    PayloadLength { expected: usize, actual: usize },
}

impl FrameHeader {
    /// A tightly packed frame.
    pub fn packed(header: Header, width_px: u32, height_px: u32, encoding: PixelEncoding) -> Self {
        Self {
            header,
            width_px,
            height_px,
            stride_bytes: width_px * encoding.bytes_per_pixel(),
            encoding,
            published_ns: 0,
        }
    }

    /// Payload length in bytes that this header describes.
    pub fn payload_len(&self) -> Result<usize, FrameError> {
        let row = u64::from(self.width_px) * u64::from(self.encoding.bytes_per_pixel());
        let bad = || FrameError::BadGeometry {
            width: self.width_px,
            height: self.height_px,
            stride: self.stride_bytes,
            encoding: self.encoding,
        };
        if self.width_px == 0 || self.height_px == 0 || u64::from(self.stride_bytes) < row {
            return Err(bad());
        }
        usize::try_from(u64::from(self.stride_bytes) * u64::from(self.height_px)).map_err(|_| bad())
    }

    /// Checks a received payload against this header before anyone reads pixels from it.
    pub fn check_payload(&self, payload: &[u8]) -> Result<(), FrameError> {
        let expected = self.payload_len()?;
        if payload.len() != expected {
            return Err(FrameError::PayloadLength {
                expected,
                actual: payload.len(),
            });
        }
        Ok(())
    }
}

/// A small JPEG of a recent frame, for the ground station: the gateway makes one every few
/// frames and sends it over Zenoh only (frames themselves never leave the vehicle).
pub const MAX_THUMBNAIL_BYTES: usize = 48 * 1024;

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct CameraThumbnail {
    /// `stamp_ns` is the frame's capture time.
    pub header: Header,
    pub width_px: u32,
    pub height_px: u32,
    pub jpeg: crate::BoundedVec<u8, MAX_THUMBNAIL_BYTES>,
}

impl_message!(FrameHeader, CameraThumbnail);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_vga_bgr_frame_needs_921600_bytes() {
        let frame = FrameHeader::packed(Header::default(), 640, 480, PixelEncoding::Bgr8);
        assert_eq!(frame.payload_len(), Ok(640 * 480 * 3));
    }

    #[test]
    fn stride_shorter_than_a_row_is_refused() {
        let mut frame = FrameHeader::packed(Header::default(), 640, 480, PixelEncoding::Bgr8);
        frame.stride_bytes = 640;
        assert!(matches!(
            frame.payload_len(),
            Err(FrameError::BadGeometry { .. })
        ));
    }

    #[test]
    fn short_payload_is_refused() {
        let frame = FrameHeader::packed(Header::default(), 4, 2, PixelEncoding::Gray8);
        assert_eq!(
            frame.check_payload(&[0; 7]),
            Err(FrameError::PayloadLength {
                expected: 8,
                actual: 7
            })
        );
    }
}
