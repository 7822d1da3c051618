//! The ground's look: a seeded procedural texture (grass with patches, fine grain and a few
//! dirt tracks), in colours far from the targets' saturated ones, fixed to the local NED frame.

use nalgebra::Matrix3;
use opencv::core::{self, Mat, Point, Scalar, Size, CV_32FC1, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;

pub struct GroundTexture {
    image: Mat,
    metres_per_px: f64,
}

impl GroundTexture {
    /// Side of the textured square, in texture pixels, centred on the NED origin.
    const SIDE_PX: i32 = 4096;
    const METRES_PER_PX: f64 = 0.1;
    /// The colour of the ground beyond the texture.
    pub const BEYOND_BGR: [u8; 3] = [62, 112, 84];

    pub fn generate(seed: u64) -> Result<Self, opencv::Error> {
        let side = Self::SIDE_PX;
        let mut rng = core::RNG::new(seed.max(1))?;
        // Smooth noise of a given feature size: white noise on a grid that coarse, blurred a
        // little and scaled up, which costs the same whatever the feature size.
        let mut field = |feature_px: i32, amplitude: f64| -> Result<Mat, opencv::Error> {
            let coarse = side / feature_px;
            let mut noise =
                Mat::new_rows_cols_with_default(coarse, coarse, CV_32FC1, Scalar::default())?;
            rng.fill(
                &mut noise,
                core::RNG_NORMAL,
                &Scalar::all(0.0),
                &Scalar::all(amplitude),
                false,
            )?;
            if feature_px == 1 {
                return Ok(noise);
            }
            let mut smooth = Mat::default();
            imgproc::gaussian_blur(
                &noise,
                &mut smooth,
                Size::new(0, 0),
                1.0,
                1.0,
                core::BORDER_REFLECT,
            )?;
            // A one-cell blur shrinks the spread to 1 / (2 sqrt(pi)); undo it.
            let mut scaled = Mat::default();
            smooth.convert_to(
                &mut scaled,
                CV_32FC1,
                2.0 * std::f64::consts::PI.sqrt(),
                0.0,
            )?;
            let mut full = Mat::default();
            imgproc::resize(
                &scaled,
                &mut full,
                Size::new(side, side),
                0.0,
                0.0,
                imgproc::INTER_CUBIC,
            )?;
            Ok(full)
        };
        // Large patches, tufts and fine grain, as one brightness field.
        let patches = field(128, 18.0)?;
        let tufts = field(8, 10.0)?;
        let grain = field(1, 6.0)?;
        let mut brightness = Mat::default();
        core::add(&patches, &tufts, &mut brightness, &core::no_array(), -1)?;
        let mut total = Mat::default();
        core::add(&brightness, &grain, &mut total, &core::no_array(), -1)?;
        // Grass-green base, each channel shifted by the same field (keeps the hue).
        let mut channels = core::Vector::<Mat>::new();
        for base in Self::BEYOND_BGR {
            let mut c = Mat::default();
            total.convert_to(&mut c, CV_32FC1, 1.0, f64::from(base))?;
            channels.push(c);
        }
        let mut merged = Mat::default();
        core::merge(&channels, &mut merged)?;
        let mut image = Mat::default();
        merged.convert_to(&mut image, CV_8UC3, 1.0, 0.0)?;
        // Dirt tracks, 3 m wide, brown-grey.
        let track = Scalar::new(96.0, 122.0, 140.0, 0.0);
        let width = (3.0 / Self::METRES_PER_PX) as i32;
        for (a, b) in [
            ((0, 1300), (side, 1700)),
            ((2900, 0), (2500, side)),
            ((0, 3600), (side, 3300)),
        ] {
            imgproc::line(
                &mut image,
                Point::new(a.0, a.1),
                Point::new(b.0, b.1),
                track,
                width,
                imgproc::LINE_AA,
                0,
            )?;
        }
        Ok(Self {
            image,
            metres_per_px: Self::METRES_PER_PX,
        })
    }

    pub fn image(&self) -> &Mat {
        &self.image
    }

    /// Texture pixel (u right, v down, 1) to ground (north, east, 1): north up, east right,
    /// the NED origin at the centre.
    pub fn ground_from_texture(&self) -> Matrix3<f64> {
        let s = self.metres_per_px;
        let half = f64::from(Self::SIDE_PX) / 2.0 * s;
        Matrix3::new(0.0, -s, half, s, 0.0, -half, 0.0, 0.0, 1.0)
    }
}
