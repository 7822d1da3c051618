//! A frame from the bus into the detector and its boxes into a `Detections` message: the
//! detector service's one step, and the in-process pipeline's.

use opencv::core::Mat;
use opencv::prelude::*;
use trackdrop_messages::{Detection, Detections, FrameHeader, PixelEncoding};

use crate::{Blob, DetectError, Detector};

#[derive(Debug, thiserror::Error)]
pub enum FrameRejected {
    #[error("only packed BGR8 frames are supported, got {0:?} with stride {1}")]
    Unsupported(PixelEncoding, u32),
    #[error(transparent)]
    Detect(#[from] DetectError),
}

/// The detections of one frame, run on a view of its pixels.
pub fn detect_frame(
    detector: &mut Detector,
    header: &FrameHeader,
    pixels: &[u8],
    min_confidence: f32,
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
    keep_best(&mut out, &blobs, min_confidence);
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

#[cfg(test)]
mod tests {
    use trackdrop_messages::Header;

    use crate::ColourDetector;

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
        let mut detector = Detector::Colour(ColourDetector::default());
        let found = detect_frame(&mut detector, &header, &pixels, 0.2).unwrap();
        assert_eq!((found.frame_seq, found.detections.len()), (9, 1));
        let d = found.detections.iter().next().unwrap();
        assert_eq!(d.centre_px, [33.5, 22.5]);
        assert_eq!((d.min_px, d.max_px), ([29.5, 19.5], [37.5, 25.5]));
        let grey = FrameHeader::packed(Header::default(), w, h, PixelEncoding::Gray8);
        assert!(matches!(
            detect_frame(&mut detector, &grey, &pixels[..(w * h) as usize], 0.2),
            Err(FrameRejected::Unsupported(..))
        ));
    }
}
