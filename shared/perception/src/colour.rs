//! The default detector: pixels whose hue, saturation and value fall in the configured ranges
//! (OpenCV's HSV: hue 0-180, so red wraps and takes two ranges), cleaned by a morphological
//! opening, grouped into connected components, and kept if their area is plausible.

use opencv::core::{self, Mat, Point, Scalar, Size, CV_32S, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trackdrop_config::{require, require_non_negative, Invalid};

use crate::{Blob, DetectError};

/// Inclusive bounds in OpenCV's HSV.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HsvRange {
    pub low: [u8; 3],
    pub high: [u8; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ColourDetector {
    /// A pixel matches if it is in any of the ranges.
    pub ranges: Vec<HsvRange>,
    pub min_area_px: f32,
    pub max_area_px: f32,
    /// Side of the square opening kernel, odd (an even one shifts the blob); 0 or 1 for none.
    pub open_px: i32,
    pub max_blobs: usize,
}

impl Default for ColourDetector {
    /// Saturated red, as the simulator's target and a typical marker.
    fn default() -> Self {
        Self {
            ranges: vec![
                HsvRange {
                    low: [0, 120, 70],
                    high: [10, 255, 255],
                },
                HsvRange {
                    low: [170, 120, 70],
                    high: [180, 255, 255],
                },
            ],
            min_area_px: 6.0,
            max_area_px: 40_000.0,
            open_px: 3,
            max_blobs: 16,
        }
    }
}

fn scalar(v: [u8; 3]) -> Scalar {
    Scalar::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]), 0.0)
}

impl ColourDetector {
    pub fn validate(&self) -> Result<(), Invalid> {
        require(
            !self.ranges.is_empty(),
            "ranges",
            &self.ranges,
            "must not be empty",
        )?;
        for r in &self.ranges {
            require(
                (0..3).all(|i| r.low[i] <= r.high[i]) && r.high[0] <= 180,
                "ranges",
                r,
                "is empty or its hue is above 180",
            )?;
        }
        require(
            self.open_px <= 1 || self.open_px % 2 == 1,
            "open_px",
            self.open_px,
            "must be odd",
        )?;
        require_non_negative(&[("min_area_px", f64::from(self.min_area_px))])?;
        require(
            self.max_area_px > self.min_area_px,
            "max_area_px",
            self.max_area_px,
            "must be above min_area_px",
        )
    }

    /// The blobs of `bgr`, largest first.
    pub fn detect(
        &self,
        bgr: &(impl MatTraitConst + core::ToInputArray),
    ) -> Result<Vec<Blob>, DetectError> {
        let blobs = self.blobs_at(bgr, Point::new(0, 0))?;
        Ok(self.largest(blobs))
    }

    /// The blobs of a frame of which only `parts` were rendered, each at its place in the
    /// frame, in the frame's pixels, largest first: those `detect` finds in the whole frame,
    /// if the rest is bare of the ranges' colours and each part reaches far enough past what
    /// it shows for the opening (`Renderer::render_regions`).
    pub fn detect_parts(&self, parts: &[(core::Rect, Mat)]) -> Result<Vec<Blob>, DetectError> {
        let mut blobs = Vec::new();
        for (region, image) in parts {
            blobs.extend(self.blobs_at(image, region.tl())?);
        }
        Ok(self.largest(blobs))
    }

    fn largest(&self, mut blobs: Vec<Blob>) -> Vec<Blob> {
        blobs.sort_by(|a, b| b.area_px.total_cmp(&a.area_px));
        blobs.truncate(self.max_blobs);
        blobs
    }

    /// The blobs of `bgr`, whose pixel (0, 0) is the frame's `origin`, in the frame's pixels.
    fn blobs_at(
        &self,
        bgr: &(impl MatTraitConst + core::ToInputArray),
        origin: Point,
    ) -> Result<Vec<Blob>, DetectError> {
        if bgr.typ() != CV_8UC3 {
            return Err(DetectError::NotBgr(bgr.typ()));
        }
        let mask = self.mask(bgr)?;
        // The opening and the labelling only ever keep pixels of the mask, so they run on the
        // box around its pixels, grown by the kernel's reach (where the frame allows), and
        // find what they would over the whole frame: the labelling was a fifth of an
        // engagement's time in `eval drops`, for a target a few hundred pixels large.
        let found = imgproc::bounding_rect(&mask)?;
        if found.area() == 0 {
            return Ok(Vec::new());
        }
        let reach = self.open_px.max(1);
        let frame = core::Rect::new(0, 0, mask.cols(), mask.rows());
        let region = core::Rect::new(
            found.x - reach,
            found.y - reach,
            found.width + 2 * reach,
            found.height + 2 * reach,
        ) & frame;
        let opened = self.open(&Mat::roi(&mask, region)?.try_clone()?)?;
        let (mut labels, mut stats, mut centroids) =
            (Mat::default(), Mat::default(), Mat::default());
        let count = imgproc::connected_components_with_stats(
            &opened,
            &mut labels,
            &mut stats,
            &mut centroids,
            8,
            CV_32S,
        )?;
        // Each blob's place in the frame is added before any rounding, so a part's blob is the
        // whole frame's to the bit.
        let (dx, dy) = (region.x + origin.x, region.y + origin.y);
        let mut blobs = Vec::new();
        // Label 0 is the background.
        for label in 1..count {
            let stat = |field: i32| stats.at_2d::<i32>(label, field).copied();
            let (x, y, w, h) = (
                stat(imgproc::CC_STAT_LEFT)? + dx,
                stat(imgproc::CC_STAT_TOP)? + dy,
                stat(imgproc::CC_STAT_WIDTH)?,
                stat(imgproc::CC_STAT_HEIGHT)?,
            );
            let area = stat(imgproc::CC_STAT_AREA)? as f32;
            if area < self.min_area_px || area > self.max_area_px {
                continue;
            }
            let cx = (*centroids.at_2d::<f64>(label, 0)? + f64::from(dx)) as f32;
            let cy = (*centroids.at_2d::<f64>(label, 1)? + f64::from(dy)) as f32;
            // A solid blob fills much of its box; a ragged one of noise does not.
            let fill = area / (w * h).max(1) as f32;
            let size = (area / (4.0 * self.min_area_px.max(1.0))).min(1.0);
            blobs.push(Blob {
                // Box edges, not pixel centres: the last pixel covers up to x + w - 0.5.
                min_px: [x as f32 - 0.5, y as f32 - 0.5],
                max_px: [(x + w) as f32 - 0.5, (y + h) as f32 - 0.5],
                centre_px: [cx, cy],
                area_px: area,
                confidence: (fill.min(1.0) * size).clamp(0.0, 1.0),
                class_id: 0,
            });
        }
        Ok(blobs)
    }

    /// The pixels in any of the ranges, 255, the others 0.
    fn mask(&self, bgr: &impl core::ToInputArray) -> Result<Mat, DetectError> {
        let mut hsv = Mat::default();
        imgproc::cvt_color(bgr, &mut hsv, imgproc::COLOR_BGR2HSV, 0)?;
        let mut mask = Mat::default();
        let mut part = Mat::default();
        for (i, r) in self.ranges.iter().enumerate() {
            core::in_range(&hsv, &scalar(r.low), &scalar(r.high), &mut part)?;
            if i == 0 {
                std::mem::swap(&mut mask, &mut part);
            } else {
                let mut both = Mat::default();
                core::bitwise_or(&mask, &part, &mut both, &core::no_array())?;
                mask = both;
            }
        }
        Ok(mask)
    }

    /// `mask` opened by the square kernel: specks smaller than it gone.
    fn open(&self, mask: &Mat) -> Result<Mat, DetectError> {
        if self.open_px <= 1 {
            return Ok(mask.clone());
        }
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            Size::new(self.open_px, self.open_px),
            Point::new(-1, -1),
        )?;
        let mut opened = Mat::default();
        imgproc::morphology_ex(
            mask,
            &mut opened,
            imgproc::MORPH_OPEN,
            &kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            imgproc::morphology_default_border_value()?,
        )?;
        Ok(opened)
    }
}

#[cfg(test)]
mod tests;
