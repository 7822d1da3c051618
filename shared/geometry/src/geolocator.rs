//! Paper eqs 5-9 chained: pixel -> ray in the camera -> gimbal base -> body -> NED -> ground.

use nalgebra::{Rotation3, Unit, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::features::{platform_features, Features};
use crate::frames::base_from_cam_rolled;
use crate::ground::{Ground, GroundError};
use crate::{CameraError, CameraModel, GimbalJoints, Mount};

/// The platform at the frame's exposure time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// The autopilot's position (centre of gravity), NED.
    pub position_ned_m: Vector3<f64>,
    pub ned_from_body: UnitQuaternion<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    /// (p, q, r) about the body FRD axes.
    pub body_rates_rad_s: Vector3<f64>,
    pub joints: GimbalJoints,
    /// The gimbal's roll joint, about the optical axis; 0 on a two-axis gimbal.
    #[serde(default)]
    pub gimbal_roll_rad: f64,
    /// (yaw, tilt) joint rates.
    pub joint_rates_rad_s: (f64, f64),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Geolocator {
    pub camera: CameraModel,
    pub mount: Mount,
    pub ground: Ground,
    /// Rays less than this far below the horizon are refused (they meet the ground far away,
    /// where a small angle error is a large position error).
    pub horizon_margin_rad: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundFix {
    pub point_ned_m: Vector3<f64>,
    pub camera_position_ned_m: Vector3<f64>,
    pub ray_in_ned: Unit<Vector3<f64>>,
    pub range_m: f64,
    pub features: Features,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeolocateError {
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Ground(#[from] GroundError),
    #[error("non-finite pose: {0}")]
    Pose(&'static str),
}

impl Geolocator {
    /// Eqs 6-7: the camera's orientation in NED.
    pub fn ned_from_cam(&self, pose: &Pose) -> Rotation3<f64> {
        pose.ned_from_body.to_rotation_matrix()
            * self.mount.body_from_base.to_rotation_matrix()
            * base_from_cam_rolled(pose.joints, pose.gimbal_roll_rad)
    }

    /// The camera's position: the autopilot's plus the lever arm P_delta.
    pub fn camera_position_ned_m(&self, pose: &Pose) -> Vector3<f64> {
        pose.position_ned_m + pose.ned_from_body * self.mount.lever_arm_in_body_m
    }

    fn check(pose: &Pose) -> Result<(), GeolocateError> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(pose.position_ned_m.as_slice()) || !finite(pose.ned_from_body.coords.as_slice())
        {
            return Err(GeolocateError::Pose("position or attitude"));
        }
        if !finite(&[
            pose.joints.yaw_rad,
            pose.joints.tilt_rad,
            pose.gimbal_roll_rad,
        ]) {
            return Err(GeolocateError::Pose("gimbal angles"));
        }
        Ok(())
    }

    /// The line of sight through `pixel`, in NED.
    pub fn ray_in_ned(
        &self,
        pixel: Vector2<f64>,
        pose: &Pose,
    ) -> Result<Unit<Vector3<f64>>, GeolocateError> {
        Self::check(pose)?;
        let ray_in_cam = self.camera.ray_in_cam(pixel)?;
        Ok(Unit::new_normalize(
            self.ned_from_cam(pose) * ray_in_cam.into_inner(),
        ))
    }

    /// Eqs 5-9: where the target seen at `pixel` is on the ground, with the features of the
    /// error model.
    pub fn locate(&self, pixel: Vector2<f64>, pose: &Pose) -> Result<GroundFix, GeolocateError> {
        let ray = self.ray_in_ned(pixel, pose)?;
        let camera = self.camera_position_ned_m(pose);
        let point = self
            .ground
            .intersect(&camera, &ray, self.horizon_margin_rad)?;
        let height = self.ground.down_below(&camera).unwrap_or(point.z) - camera.z;
        Ok(GroundFix {
            point_ned_m: point,
            camera_position_ned_m: camera,
            ray_in_ned: ray,
            range_m: (point - camera).norm(),
            features: platform_features(
                &pose.body_rates_rad_s,
                pose.joint_rates_rad_s,
                height,
                &ray,
                &pose.velocity_ned_m_s,
            ),
        })
    }

    /// Where a point in NED appears in the image: the inverse of [`Geolocator::locate`].
    pub fn pixel_of(
        &self,
        point_ned_m: &Vector3<f64>,
        pose: &Pose,
    ) -> Result<Vector2<f64>, GeolocateError> {
        Self::check(pose)?;
        let in_cam =
            self.ned_from_cam(pose).inverse() * (point_ned_m - self.camera_position_ned_m(pose));
        Ok(self.camera.project(&in_cam)?)
    }
}

#[cfg(test)]
mod tests;
