//! Camera thumbnails for the ground: every `every`-th frame, scaled to `width_px` wide and
//! JPEG-encoded, straight onto Zenoh as `camera/thumbnail` (frames never leave the vehicle).

use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::zenoh::ZenohBus;
use trackdrop_bus::{FrameSubscriber, Publisher, Transport};
use trackdrop_messages::{topics, BoundedVec, CameraThumbnail, FrameHeader, MAX_THUMBNAIL_BYTES};
use trackdrop_record::frame_jpeg;
use trackdrop_runtime::{require, Invalid, RunError, SharedCounters, StopFlag};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThumbnailConfig {
    /// One thumbnail per this many frames (5 at 15 Hz: 3 a second).
    pub every: u32,
    pub width_px: u32,
    pub jpeg_quality: i32,
}

impl Default for ThumbnailConfig {
    fn default() -> Self {
        Self {
            every: 5,
            width_px: 320,
            jpeg_quality: 60,
        }
    }
}

impl ThumbnailConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        require(self.every >= 1, "every", self.every, "must be at least 1")?;
        require(
            (16..=1280).contains(&self.width_px),
            "width_px",
            self.width_px,
            "is outside 16..1280",
        )?;
        require(
            (1..=100).contains(&self.jpeg_quality),
            "jpeg_quality",
            self.jpeg_quality,
            "is outside 1..100",
        )
    }
}

/// Why a frame has no thumbnail (counted as a rejection).
#[derive(Debug, thiserror::Error)]
enum NoThumbnail {
    #[error("the frame does not encode as JPEG: {0}")]
    Encode(#[from] opencv::Error),
    #[error(
        "a {0} byte JPEG is over the {MAX_THUMBNAIL_BYTES} bytes a thumbnail holds: lower \
         width_px or jpeg_quality"
    )]
    TooLarge(usize),
}

/// A thumbnail of one frame, or why there is none.
fn thumbnail(
    config: &ThumbnailConfig,
    header: &FrameHeader,
    pixels: &[u8],
) -> Result<CameraThumbnail, NoThumbnail> {
    let jpeg = frame_jpeg(header, pixels, config.jpeg_quality, Some(config.width_px))?;
    let size = jpeg.bytes.len();
    if size > MAX_THUMBNAIL_BYTES {
        return Err(NoThumbnail::TooLarge(size));
    }
    let mut out = CameraThumbnail {
        header: header.header,
        width_px: jpeg.width_px,
        height_px: jpeg.height_px,
        ..Default::default()
    };
    // Within the bound just checked, so nothing is dropped.
    (out.jpeg, _) = BoundedVec::from_iter_truncating(jpeg.bytes);
    Ok(out)
}

/// Runs on its own thread with its own iceoryx2 node until `stop`.
pub fn run(
    zenoh: Arc<ZenohBus>,
    vehicle: &str,
    name: &str,
    config: ThumbnailConfig,
    counters: SharedCounters,
    stop: StopFlag,
) -> Result<(), RunError> {
    let bus = IpcBus::open(vehicle, name)?;
    let mut frames = bus.frame_subscriber(topics::CAMERA_FRAME)?;
    let mut out = zenoh.publisher(topics::CAMERA_THUMBNAIL)?;
    let mut count = 0u64;
    while !stop.is_requested() {
        loop {
            let made = frames.try_recv_with(|header, pixels| {
                let due = count % u64::from(config.every) == 0;
                count += 1;
                due.then(|| thumbnail(&config, header, pixels))
            });
            match made {
                Ok(Some(Some(Ok(thumb)))) => {
                    out.send(&thumb)?;
                    counters.published();
                }
                Ok(Some(Some(Err(why)))) => counters.reject(&why),
                Ok(Some(None)) => {}
                Ok(None) => break,
                Err(e) if e.is_bad_message() => counters.reject(&e),
                Err(e) => return Err(e.into()),
            }
        }
        bus.wait_any(&[frames.waker()], Duration::from_millis(100))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use opencv::core::Vector;
    use opencv::imgcodecs;
    use opencv::prelude::*;
    use trackdrop_messages::{Header, PixelEncoding};

    use super::*;

    #[test]
    fn a_frame_becomes_a_small_jpeg_of_the_same_picture() {
        let (w, h) = (640u32, 480u32);
        let mut pixels = vec![40u8; (w * h * 3) as usize];
        // The right half white: the thumbnail's right half must be white too.
        for row in pixels.chunks_exact_mut((w * 3) as usize) {
            row[(w * 3 / 2) as usize..].fill(255);
        }
        let header = FrameHeader::packed(
            Header {
                stamp_ns: 77,
                seq: 3,
                ..Default::default()
            },
            w,
            h,
            PixelEncoding::Bgr8,
        );
        let thumb = thumbnail(&ThumbnailConfig::default(), &header, &pixels).unwrap();
        assert_eq!(
            (thumb.width_px, thumb.height_px, thumb.header.stamp_ns),
            (320, 240, 77)
        );
        let bytes: Vec<u8> = thumb.jpeg.iter().copied().collect();
        assert!(bytes.len() < 8_000, "{} bytes", bytes.len());
        let decoded =
            imgcodecs::imdecode(&Vector::<u8>::from_slice(&bytes), imgcodecs::IMREAD_COLOR)
                .unwrap();
        let at = |x: i32| decoded.at_2d::<opencv::core::Vec3b>(120, x).unwrap()[0];
        assert!(
            at(40).abs_diff(40) <= 4 && at(280) >= 250,
            "{} {}",
            at(40),
            at(280)
        );
    }
}
