//! The pinhole camera with OpenCV's distortion model (k1, k2, p1, p2, k3, k4, k5, k6), as
//! produced by `calibrateCamera`.

use nalgebra::{Matrix2, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// OpenCV's coefficients; the rational terms k4..k6 are zero for the common 5-term model.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
    pub k4: f64,
    pub k5: f64,
    pub k6: f64,
}

impl Distortion {
    /// From OpenCV's coefficient vector (4, 5 or 8 values).
    pub fn from_opencv(coefficients: &[f64]) -> Result<Self, CameraError> {
        let c = |i: usize| coefficients.get(i).copied().unwrap_or(0.0);
        match coefficients.len() {
            0 | 4 | 5 | 8 => Ok(Self { k1: c(0), k2: c(1), p1: c(2), p2: c(3), k3: c(4), k4: c(5), k5: c(6), k6: c(7) }),
            n => Err(CameraError::Invalid(format!(
                "{n} distortion coefficients; supported are OpenCV's 4, 5 or 8 (thin-prism and tilt terms are not)"
            ))),
        }
    }

    /// Normalised undistorted image coordinates to distorted ones.
    fn apply(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = (1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3)))
            / (1.0 + r2 * (self.k4 + r2 * (self.k5 + r2 * self.k6)));
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Inverts [`Distortion::apply`]: OpenCV's fixed-point iteration, then Newton steps, so that
    /// strong distortion still round-trips to well under a micro-pixel.
    fn remove(&self, distorted: Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        let mut p = distorted;
        for _ in 0..20 {
            let (x, y) = (p.x, p.y);
            let r2 = x * x + y * y;
            let inverse_radial = (1.0 + r2 * (self.k4 + r2 * (self.k5 + r2 * self.k6)))
                / (1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3)));
            let tangential = Vector2::new(
                2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
                self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
            );
            p = (distorted - tangential) * inverse_radial;
        }
        for _ in 0..20 {
            let residual = self.apply(p) - distorted;
            if residual.norm() < 1e-15 {
                return Ok(p);
            }
            let h = 1e-7;
            let dx = (self.apply(p + Vector2::new(h, 0.0)) - self.apply(p - Vector2::new(h, 0.0)))
                / (2.0 * h);
            let dy = (self.apply(p + Vector2::new(0.0, h)) - self.apply(p - Vector2::new(0.0, h)))
                / (2.0 * h);
            let step = Matrix2::from_columns(&[dx, dy])
                .try_inverse()
                .ok_or(CameraError::Undistortion)?
                * residual;
            p -= step;
        }
        if (self.apply(p) - distorted).norm() < 1e-12 {
            Ok(p)
        } else {
            Err(CameraError::Undistortion)
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("invalid camera model: {0}")]
    Invalid(String),
    #[error("pixel ({u}, {v}) is not finite or outside the {width}x{height} image")]
    PixelOutside {
        u: f64,
        v: f64,
        width: u32,
        height: u32,
    },
    #[error("the point is behind the camera")]
    BehindCamera,
    #[error("the distortion model cannot be inverted at this pixel")]
    Undistortion,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub distortion: Distortion,
}

impl CameraModel {
    /// The paper's eq 4 camera: focal length f, principal point at the image centre, no
    /// distortion.
    pub fn ideal(focal_px: f64, width_px: u32, height_px: u32) -> Result<Self, CameraError> {
        Self {
            width_px,
            height_px,
            fx_px: focal_px,
            fy_px: focal_px,
            cx_px: f64::from(width_px) / 2.0,
            cy_px: f64::from(height_px) / 2.0,
            distortion: Distortion::default(),
        }
        .validated()
    }

    pub fn validated(self) -> Result<Self, CameraError> {
        let ok = self.width_px > 0
            && self.height_px > 0
            && self.fx_px > 0.0
            && self.fy_px > 0.0
            && [self.fx_px, self.fy_px, self.cx_px, self.cy_px]
                .iter()
                .all(|v| v.is_finite());
        if ok {
            Ok(self)
        } else {
            Err(CameraError::Invalid(format!(
                "need a positive image size and focal lengths, finite principal point: {self:?}"
            )))
        }
    }

    /// The unit ray through `pixel` (u right, v down, pixel centres at integers, as OpenCV),
    /// in the optical frame.
    pub fn ray_in_cam(&self, pixel: Vector2<f64>) -> Result<Unit<Vector3<f64>>, CameraError> {
        let inside = pixel.iter().all(|v| v.is_finite())
            && (-0.5..f64::from(self.width_px) - 0.5).contains(&pixel.x)
            && (-0.5..f64::from(self.height_px) - 0.5).contains(&pixel.y);
        if !inside {
            return Err(CameraError::PixelOutside {
                u: pixel.x,
                v: pixel.y,
                width: self.width_px,
                height: self.height_px,
            });
        }
        let distorted = Vector2::new(
            (pixel.x - self.cx_px) / self.fx_px,
            (pixel.y - self.cy_px) / self.fy_px,
        );
        let p = self.distortion.remove(distorted)?;
        Ok(Unit::new_normalize(Vector3::new(p.x, p.y, 1.0)))
    }

    /// Where a point in the optical frame appears in the image.
    pub fn project(&self, point_in_cam: &Vector3<f64>) -> Result<Vector2<f64>, CameraError> {
        if point_in_cam.z <= 0.0 {
            return Err(CameraError::BehindCamera);
        }
        let d = self.distortion.apply(Vector2::new(
            point_in_cam.x / point_in_cam.z,
            point_in_cam.y / point_in_cam.z,
        ));
        Ok(Vector2::new(
            self.fx_px * d.x + self.cx_px,
            self.fy_px * d.y + self.cy_px,
        ))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use proptest::prelude::*;

    use super::*;

    /// A strongly distorted 640x480 camera, shared by the geometry tests.
    pub(crate) fn distorted_camera() -> CameraModel {
        CameraModel {
            width_px: 640,
            height_px: 480,
            fx_px: 520.0,
            fy_px: 515.0,
            cx_px: 322.5,
            cy_px: 236.0,
            distortion: Distortion::from_opencv(&[-0.28, 0.09, 0.001, -0.0005, -0.012]).unwrap(),
        }
    }

    #[test]
    fn the_ideal_camera_is_eq_4() {
        // eq 4: phi = -atan((rho_x - W/2) / f); the ray's slope is tan of that angle's negative.
        let camera = CameraModel::ideal(500.0, 640, 480).unwrap();
        let ray = camera.ray_in_cam(Vector2::new(420.0, 200.0)).unwrap();
        let phi: f64 = -((420.0 - 320.0) / 500.0f64).atan();
        let theta: f64 = -((200.0 - 240.0) / 500.0f64).atan();
        assert!((ray.x / ray.z + phi.tan()).abs() < 1e-15);
        assert!((ray.y / ray.z + theta.tan()).abs() < 1e-15);
    }

    proptest! {
        #[test]
        fn pixels_round_trip_through_the_ray_within_a_micro_pixel(u in -0.4f64..639.4, v in -0.4f64..479.4) {
            let camera = distorted_camera();
            let ray = camera.ray_in_cam(Vector2::new(u, v)).unwrap();
            let back = camera.project(&(ray.into_inner() * 37.0)).unwrap();
            prop_assert!((back - Vector2::new(u, v)).norm() < 1e-6, "{back} vs ({u}, {v})");
        }
    }

    #[test]
    fn pixels_outside_the_image_or_not_finite_are_refused() {
        let camera = distorted_camera();
        for pixel in [
            Vector2::new(640.0, 10.0),
            Vector2::new(10.0, -1.0),
            Vector2::new(f64::NAN, 3.0),
        ] {
            assert!(matches!(
                camera.ray_in_cam(pixel),
                Err(CameraError::PixelOutside { .. })
            ));
        }
    }

    #[test]
    fn an_unsupported_coefficient_count_is_refused_by_name() {
        let err = Distortion::from_opencv(&[0.0; 14]).unwrap_err();
        assert!(err.to_string().contains("14 distortion coefficients"));
    }
}
