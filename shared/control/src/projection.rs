//! From the world to the tracking plane: where the line of sight to a tracked target meets the
//! plane L below the gimbal base (P_target of eq 26), and how fast that point moves (V_target),
//! including the base's own rotation.

use nalgebra::{UnitQuaternion, Vector2, Vector3};

use crate::TrackingPlane;

/// The gimbal base in the world: its attitude, position and motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasePose {
    /// Rotation taking NED vectors into the base frame (x forward, y right, z down).
    pub base_from_ned: UnitQuaternion<f64>,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    /// The base's angular velocity, in base axes.
    pub rates_in_base_rad_s: Vector3<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ProjectionError {
    /// The target is not far enough below the base plane: its line of sight meets the tracking
    /// plane too far out to steer by, or never.
    #[error("the target is {depression_deg:.2} deg below the gimbal base's plane, less than {MIN_DEPRESSION_DEG} deg")]
    NotBelow { depression_deg: f64 },
    #[error("non-finite pose or track")]
    NotFinite,
}

/// P_target and V_target on `plane` for a target at `target_position_ned_m` moving at
/// `target_velocity_ned_m_s`, seen from `base`.
/// A tilt of 85 degrees from nadir puts the plane point at 11 L; beyond that it is not a
/// useful steering target.
pub const MIN_DEPRESSION_DEG: f64 = 5.0;

pub fn project(
    plane: &TrackingPlane,
    base: &BasePose,
    target_position_ned_m: &Vector3<f64>,
    target_velocity_ned_m_s: &Vector3<f64>,
) -> Result<(Vector2<f64>, Vector2<f64>), ProjectionError> {
    let los_in_base = base.base_from_ned * (target_position_ned_m - base.position_ned_m);
    // A vector fixed in the world seen from a rotating frame changes by -omega x d.
    let los_rate_in_base = base.base_from_ned * (target_velocity_ned_m_s - base.velocity_ned_m_s)
        - base.rates_in_base_rad_s.cross(&los_in_base);
    if !(los_in_base
        .iter()
        .chain(los_rate_in_base.iter())
        .all(|v| v.is_finite()))
    {
        return Err(ProjectionError::NotFinite);
    }
    let depression_deg = (los_in_base.z / los_in_base.norm()).asin().to_degrees();
    if depression_deg.is_nan() || depression_deg < MIN_DEPRESSION_DEG {
        return Err(ProjectionError::NotBelow { depression_deg });
    }
    let l = plane.distance_m;
    let (d, dz) = (los_in_base.xy(), los_in_base.z);
    let point = d * (l / dz);
    let velocity = (los_rate_in_base.xy() * dz - d * los_rate_in_base.z) * (l / (dz * dz));
    Ok((point, velocity))
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLANE: TrackingPlane = TrackingPlane { distance_m: 10.0 };

    #[test]
    fn a_target_straight_below_a_level_base_is_at_the_origin() {
        let base = BasePose {
            base_from_ned: UnitQuaternion::identity(),
            position_ned_m: Vector3::new(0.0, 0.0, -80.0),
            velocity_ned_m_s: Vector3::zeros(),
            rates_in_base_rad_s: Vector3::zeros(),
        };
        let (point, _) = project(&PLANE, &base, &Vector3::zeros(), &Vector3::zeros()).unwrap();
        assert!(point.norm() < 1e-12);
    }

    #[test]
    fn the_plane_velocity_matches_finite_differences_with_a_rotating_moving_base() {
        let target = |t: f64| Vector3::new(30.0 + 2.0 * t, -5.0 + 0.5 * t, 0.0);
        let target_velocity = Vector3::new(2.0, 0.5, 0.0);
        let rates = Vector3::new(0.05, -0.1, 0.2);
        let base = |t: f64| BasePose {
            base_from_ned: UnitQuaternion::from_scaled_axis(-rates * t)
                * UnitQuaternion::from_euler_angles(0.05, -0.1, 0.4).inverse(),
            position_ned_m: Vector3::new(3.0 * t, 0.0, -20.0),
            velocity_ned_m_s: Vector3::new(3.0, 0.0, 0.0),
            rates_in_base_rad_s: rates,
        };
        let h = 1e-5;
        let at = |t: f64| project(&PLANE, &base(t), &target(t), &target_velocity).unwrap();
        let numeric = (at(h).0 - at(-h).0) / (2.0 * h);
        let (_, analytic) = at(0.0);
        assert!(
            (numeric - analytic).norm() < 1e-6,
            "{numeric} vs {analytic}"
        );
    }

    #[test]
    fn a_target_above_the_base_has_no_point_on_the_plane() {
        let base = BasePose {
            base_from_ned: UnitQuaternion::identity(),
            position_ned_m: Vector3::new(0.0, 0.0, -20.0),
            velocity_ned_m_s: Vector3::zeros(),
            rates_in_base_rad_s: Vector3::zeros(),
        };
        let above = Vector3::new(10.0, 0.0, -30.0);
        assert!(matches!(
            project(&PLANE, &base, &above, &Vector3::zeros()),
            Err(ProjectionError::NotBelow { .. })
        ));
    }
}
