//! The rotations between the camera, the gimbal base, the body and NED (paper eqs 6-7, in the
//! design brief's gimbal convention).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Gimbal joint angles: yaw about the base's down axis (positive turns right), tilt from nadir
/// (positive raises the optical axis toward the nose).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GimbalJoints {
    pub yaw_rad: f64,
    pub tilt_rad: f64,
}

/// An angle brought into [-pi, pi).
pub fn wrap_pi(angle_rad: f64) -> f64 {
    (angle_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The camera at yaw 0, tilt 0: optical axis (z) along the base's down axis, image right (x)
/// along the base's right axis, image down (y) toward the tail.
fn base_from_cam_at_rest() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, -1.0, 0.0, //
        1.0, 0.0, 0.0, //
        0.0, 0.0, 1.0,
    ))
}

/// Paper eq 7 in our convention: the camera's orientation in the gimbal base frame.
pub fn base_from_cam(joints: GimbalJoints) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), joints.yaw_rad)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), joints.tilt_rad)
        * base_from_cam_at_rest()
}

/// [`base_from_cam`] for a gimbal that rolls too: the roll joint turns the camera about its own
/// optical axis, innermost, as a mount's quaternion in Euler order (yaw, pitch, roll) holds it
/// (ArduPilot's `AP_Mount_Backend.cpp`: `Quaternion::from_euler(roll, pitch, yaw)`).
pub fn base_from_cam_rolled(joints: GimbalJoints, roll_rad: f64) -> Rotation3<f64> {
    base_from_cam(joints) * Rotation3::from_axis_angle(&Vector3::z_axis(), roll_rad)
}

/// How the gimbal base sits on the body: a rotation and the lever arm P_delta from the centre
/// of gravity (where the autopilot's position refers) to the gimbal's rotation centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mount {
    pub body_from_base: UnitQuaternion<f64>,
    pub lever_arm_in_body_m: Vector3<f64>,
}

impl Default for Mount {
    fn default() -> Self {
        Self {
            body_from_base: UnitQuaternion::identity(),
            lever_arm_in_body_m: Vector3::zeros(),
        }
    }
}

/// Attitude from the autopilot's ZYX Euler angles (yaw, pitch, roll), as `ned_from_body`.
pub fn ned_from_body_euler(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, yaw_rad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_rest_the_camera_looks_down_with_the_image_top_toward_the_nose() {
        let r = base_from_cam(GimbalJoints::default());
        assert!((r * Vector3::z() - Vector3::z()).norm() < 1e-15);
        // Image up is -y in the optical frame.
        assert!((r * -Vector3::y() - Vector3::x()).norm() < 1e-15);
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn tilt_raises_the_axis_toward_the_nose_and_yaw_turns_it_right() {
        let tilted = base_from_cam(GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 0.3,
        }) * Vector3::z();
        assert!(tilted.x > 0.0 && tilted.y.abs() < 1e-15);
        let turned = base_from_cam(GimbalJoints {
            yaw_rad: 0.5,
            tilt_rad: 0.3,
        }) * Vector3::z();
        assert!(turned.y > 0.0);
        // Same point on a plane L below as the control crate's eq 23: L tan(tilt) [cos, sin](yaw).
        let on_plane = turned / turned.z * 10.0;
        assert!((on_plane.x - 10.0 * 0.3f64.tan() * 0.5f64.cos()).abs() < 1e-12);
        assert!((on_plane.y - 10.0 * 0.3f64.tan() * 0.5f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn the_roll_joint_turns_the_image_about_the_optical_axis_and_leaves_the_axis() {
        let joints = GimbalJoints {
            yaw_rad: 0.4,
            tilt_rad: 0.6,
        };
        let rolled = base_from_cam_rolled(joints, 0.2);
        let plain = base_from_cam(joints);
        assert!((rolled * Vector3::z() - plain * Vector3::z()).norm() < 1e-15);
        let angle = (rolled * Vector3::x()).angle(&(plain * Vector3::x()));
        assert!((angle - 0.2).abs() < 1e-12);
        // Looking ahead, a positive roll lowers the image's right side, as a body's roll does.
        let ahead = GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: std::f64::consts::FRAC_PI_2,
        };
        let right = base_from_cam_rolled(ahead, 0.1) * Vector3::x();
        assert!((right - Vector3::new(0.0, 0.1f64.cos(), 0.1f64.sin())).norm() < 1e-15);
    }

    #[test]
    fn a_positive_yaw_of_the_body_turns_the_nose_east() {
        let q = ned_from_body_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!((q * Vector3::x() - Vector3::y()).norm() < 1e-15);
    }
}
