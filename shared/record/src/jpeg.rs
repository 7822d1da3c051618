//! Camera frames as JPEG, for the log's images and the ground's thumbnails: a view of the
//! frame's pixels (stride and grey handled), scaled down if asked, encoded by OpenCV.

use opencv::core::{Mat, Range, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use trackdrop_messages::FrameHeader;

pub struct Jpeg {
    pub bytes: Vec<u8>,
    pub width_px: u32,
    pub height_px: u32,
}

/// The frame as a JPEG of `quality` (1-100), `width_px` wide if given (the aspect kept).
pub fn frame_jpeg(
    header: &FrameHeader,
    pixels: &[u8],
    quality: i32,
    width_px: Option<u32>,
) -> Result<Jpeg, opencv::Error> {
    let channels = header.encoding.bytes_per_pixel();
    let rows = Mat::new_rows_cols_with_data::<u8>(
        header.height_px as i32,
        header.stride_bytes as i32,
        pixels,
    )?;
    let packed = rows.col_range(&Range::new(0, (header.width_px * channels) as i32)?)?;
    let image = packed.reshape(channels as i32, header.height_px as i32)?;
    let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    let mut bytes = Vector::<u8>::new();
    let (width_px, height_px) = match width_px.filter(|w| *w != header.width_px) {
        None => {
            imgcodecs::imencode(".jpg", &image, &mut bytes, &params)?;
            (header.width_px, header.height_px)
        }
        Some(width) => {
            let height = (u64::from(width) * u64::from(header.height_px)
                / u64::from(header.width_px).max(1))
            .max(1) as u32;
            let mut small = Mat::default();
            imgproc::resize(
                &image,
                &mut small,
                Size::new(width as i32, height as i32),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )?;
            imgcodecs::imencode(".jpg", &small, &mut bytes, &params)?;
            (width, height)
        }
    };
    Ok(Jpeg {
        bytes: bytes.to_vec(),
        width_px,
        height_px,
    })
}
