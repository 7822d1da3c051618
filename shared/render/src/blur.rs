//! Motion blur: the exposure integrates the image as it slides by `motion` pixels, which is a
//! convolution with a line segment of that length and direction.

use nalgebra::Vector2;
use opencv::core::{self, Mat, Point, Scalar, CV_32FC1};
use opencv::imgproc;
use opencv::prelude::*;

/// Longer than this is a smear no detector gets anything out of; the kernel stays bounded.
const MAX_LENGTH_PX: f64 = 60.0;

/// Blurs `src` into `dst` along `motion`; under half a pixel of motion it is a copy.
pub fn apply(src: &Mat, dst: &mut Mat, motion: Vector2<f64>) -> Result<(), opencv::Error> {
    let length = motion.norm();
    if length < 0.5 {
        src.copy_to(dst)?;
        return Ok(());
    }
    let length = length.min(MAX_LENGTH_PX);
    let motion = motion.normalize() * length;
    let half = reach_px(motion);
    let side = 2 * half + 1;
    let mut kernel = Mat::new_rows_cols_with_default(side, side, CV_32FC1, Scalar::default())?;
    let samples = (4.0 * length).ceil() as usize + 1;
    for i in 0..samples {
        let f = i as f64 / (samples - 1) as f64 - 0.5;
        let p = motion * f;
        let (u, v) = (
            (p.x.round() as i32 + half).clamp(0, side - 1),
            (p.y.round() as i32 + half).clamp(0, side - 1),
        );
        *kernel.at_2d_mut::<f32>(v, u)? += 1.0 / samples as f32;
    }
    imgproc::filter_2d(
        src,
        dst,
        -1,
        &kernel,
        Point::new(-1, -1),
        0.0,
        core::BORDER_REPLICATE,
    )?;
    Ok(())
}

/// How many pixels from where it is a pixel's smear reaches along `motion`: the kernel's half
/// side, 0 under half a pixel of motion.
pub fn reach_px(motion: Vector2<f64>) -> i32 {
    let length = motion.norm();
    if length < 0.5 {
        0
    } else {
        (length.min(MAX_LENGTH_PX) / 2.0).ceil() as i32
    }
}
