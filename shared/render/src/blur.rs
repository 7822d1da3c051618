//! Motion blur: the exposure integrates the image as it slides by `motion` pixels, which is a
//! convolution with a line segment of that length and direction.

use nalgebra::Vector2;
use opencv::core::{self, Mat, Point, Scalar, CV_32FC1};
use opencv::imgproc;
use opencv::prelude::*;

/// Blurs `src` into `dst` along `motion`; under half a pixel of motion it is a copy.
pub fn apply(src: &Mat, dst: &mut Mat, motion: Vector2<f64>) -> Result<(), opencv::Error> {
    let length = motion.norm();
    if length < 0.5 {
        src.copy_to(dst)?;
        return Ok(());
    }
    // Longer than this is a smear no detector gets anything out of; keep the kernel bounded.
    let length = length.min(60.0);
    let motion = motion.normalize() * length;
    let half = (length / 2.0).ceil() as i32;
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
