use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
pub use trackdrop_geometry::GimbalJoints;

/// The plane parallel to the gimbal base, `distance_m` (the paper's L) below it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingPlane {
    pub distance_m: f64,
}

impl TrackingPlane {
    /// Eq 23 in our convention: where the optical axis meets the plane (forward, right).
    pub fn point(&self, a: GimbalJoints) -> Vector2<f64> {
        let r = self.distance_m * a.tilt_rad.tan();
        Vector2::new(r * a.yaw_rad.cos(), r * a.yaw_rad.sin())
    }

    /// Eq 24: d(point)/d(yaw, tilt).
    pub fn jacobian(&self, a: GimbalJoints) -> Matrix2<f64> {
        let l = self.distance_m;
        let (s, c) = a.yaw_rad.sin_cos();
        let tan = a.tilt_rad.tan();
        let sec2 = 1.0 / a.tilt_rad.cos().powi(2);
        Matrix2::new(-l * tan * s, l * c * sec2, l * tan * c, l * s * sec2)
    }

    /// Eq 25: the point's velocity on the plane for joint rates (yaw, tilt).
    pub fn velocity(&self, a: GimbalJoints, rates: Vector2<f64>) -> Vector2<f64> {
        self.jacobian(a) * rates
    }

    /// The angles that put the optical axis on `point`. At the plane's origin (nadir) any yaw
    /// does: the one given is kept.
    pub fn angles_of(&self, point: Vector2<f64>, yaw_at_nadir_rad: f64) -> GimbalJoints {
        let r = point.norm();
        GimbalJoints {
            yaw_rad: if r > 0.0 {
                point.y.atan2(point.x)
            } else {
                yaw_at_nadir_rad
            },
            tilt_rad: (r / self.distance_m).atan(),
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    const PLANE: TrackingPlane = TrackingPlane { distance_m: 10.0 };

    #[test]
    fn yaw_zero_and_positive_tilt_look_forward_and_positive_yaw_turns_right() {
        let forward = PLANE.point(GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 0.4,
        });
        assert!(forward.x > 0.0 && forward.y.abs() < 1e-12);
        let right = PLANE.point(GimbalJoints {
            yaw_rad: std::f64::consts::FRAC_PI_2,
            tilt_rad: 0.4,
        });
        assert!(right.y > 0.0 && right.x.abs() < 1e-9);
    }

    proptest! {
        #[test]
        fn the_jacobian_matches_finite_differences(yaw in -3.1f64..3.1, tilt in 0.0f64..1.3) {
            let a = GimbalJoints { yaw_rad: yaw, tilt_rad: tilt };
            let h = 1e-6;
            let d_yaw = (PLANE.point(GimbalJoints { yaw_rad: yaw + h, ..a }) - PLANE.point(GimbalJoints { yaw_rad: yaw - h, ..a })) / (2.0 * h);
            let d_tilt = (PLANE.point(GimbalJoints { tilt_rad: tilt + h, ..a }) - PLANE.point(GimbalJoints { tilt_rad: tilt - h, ..a })) / (2.0 * h);
            let j = PLANE.jacobian(a);
            prop_assert!((j.column(0) - d_yaw).norm() < 1e-5 * (1.0 + d_yaw.norm()));
            prop_assert!((j.column(1) - d_tilt).norm() < 1e-5 * (1.0 + d_tilt.norm()));
        }

        #[test]
        fn the_determinant_is_the_papers(yaw in -3.1f64..3.1, tilt in 0.0f64..1.3) {
            let a = GimbalJoints { yaw_rad: yaw, tilt_rad: tilt };
            let expected = -PLANE.distance_m.powi(2) * tilt.tan() / tilt.cos().powi(2);
            prop_assert!((PLANE.jacobian(a).determinant() - expected).abs() < 1e-9 * (1.0 + expected.abs()));
        }

        #[test]
        fn angles_of_inverts_point(yaw in -3.1f64..3.1, tilt in 0.01f64..1.3) {
            let a = GimbalJoints { yaw_rad: yaw, tilt_rad: tilt };
            let back = PLANE.angles_of(PLANE.point(a), 0.0);
            prop_assert!((back.yaw_rad - yaw).abs() < 1e-9 && (back.tilt_rad - tilt).abs() < 1e-9);
        }
    }

    #[test]
    fn the_jacobian_is_singular_at_nadir() {
        assert!(
            PLANE
                .jacobian(GimbalJoints {
                    yaw_rad: 0.7,
                    tilt_rad: 0.0
                })
                .determinant()
                .abs()
                < 1e-12
        );
    }
}
