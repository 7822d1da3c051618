//! The line format of `trackdrop geolocate` (docs/geolocate.md): one observation with the pose
//! it was taken from, as users have it in their own logs (Euler or quaternion attitude, NED or
//! WGS84 position, the paper's eq 4 camera or an OpenCV calibration file).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};
use serde::Deserialize;

use crate::calibration::{self, CalibrationError};
use crate::frames::ned_from_body_euler;
use crate::geodesy::{Home, Wgs84};
use crate::ground::Ground;
use crate::{CameraError, CameraModel, GeolocateError, Geolocator, GimbalJoints, GroundFix};
use crate::{Mount, Pose};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gimbal {
    pub yaw_deg: f64,
    pub tilt_deg: f64,
    #[serde(default)]
    pub yaw_rate_deg_s: f64,
    #[serde(default)]
    pub tilt_rate_deg_s: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum Attitude {
    Euler {
        roll_deg: f64,
        pitch_deg: f64,
        yaw_deg: f64,
    },
    Quaternion {
        quaternion_wxyz: [f64; 4],
    },
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    pub pixel: [f64; 2],
    pub image_size: Option<[u32; 2]>,
    /// The paper's eq 4 camera; or `calibration`, an OpenCV calibration file.
    pub focal_px: Option<f64>,
    pub calibration: Option<PathBuf>,
    pub gimbal: Gimbal,
    pub attitude: Attitude,
    pub position_ned_m: Option<[f64; 3]>,
    pub position_wgs84: Option<Wgs84>,
    pub home: Option<Wgs84>,
    pub ground_down_m: Option<f64>,
    pub ground_altitude_m: Option<f64>,
    #[serde(default)]
    pub velocity_ned_m_s: [f64; 3],
    #[serde(default)]
    pub body_rates_deg_s: [f64; 3],
    #[serde(default)]
    pub lever_arm_m: [f64; 3],
    #[serde(default)]
    pub mount_rpy_deg: [f64; 3],
    #[serde(default = "default_margin")]
    pub horizon_margin_deg: f64,
}

fn default_margin() -> f64 {
    2.0
}

#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error("give exactly one of `{0}` and `{1}`")]
    OneOf(&'static str, &'static str),
    #[error("`{0}` needs `{1}`")]
    Needs(&'static str, &'static str),
    #[error("quaternion of norm {0} is not an attitude")]
    NotAnAttitude(f64),
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Geolocate(#[from] GeolocateError),
}

/// Where a request's pixel lies on the ground; in WGS84 too when the request has a home.
#[derive(Debug, Clone, PartialEq)]
pub struct Located {
    pub fix: GroundFix,
    pub wgs84: Option<Wgs84>,
}

/// Calibration files, each read once per path and image size by `read` (the caller's file
/// system, or a test's).
pub struct Cameras<R> {
    read: R,
    models: HashMap<(PathBuf, Option<[u32; 2]>), CameraModel>,
}

impl<R: FnMut(&Path) -> std::io::Result<String>> Cameras<R> {
    pub fn new(read: R) -> Self {
        Self {
            read,
            models: HashMap::new(),
        }
    }

    fn get(&mut self, request: &Request) -> Result<CameraModel, RequestError> {
        match (&request.calibration, request.focal_px) {
            (Some(path), None) => {
                let key = (path.clone(), request.image_size);
                if let Some(camera) = self.models.get(&key) {
                    return Ok(*camera);
                }
                let size = request.image_size.map(|[w, h]| (w, h));
                let camera = calibration::from_file(path, size, &mut self.read)?;
                self.models.insert(key, camera);
                Ok(camera)
            }
            (None, Some(f)) => {
                let [w, h] = request
                    .image_size
                    .ok_or(RequestError::Needs("focal_px", "image_size"))?;
                Ok(CameraModel::ideal(f, w, h)?)
            }
            _ => Err(RequestError::OneOf("focal_px", "calibration")),
        }
    }
}

impl Request {
    pub fn locate<R: FnMut(&Path) -> std::io::Result<String>>(
        &self,
        cameras: &mut Cameras<R>,
    ) -> Result<Located, RequestError> {
        let home = self.home.map(Home);
        let position = match (self.position_ned_m, &self.position_wgs84) {
            (Some(p), None) => Vector3::from(p),
            (None, Some(wgs)) => home
                .ok_or(RequestError::Needs("position_wgs84", "home"))?
                .to_ned(wgs),
            _ => return Err(RequestError::OneOf("position_ned_m", "position_wgs84")),
        };
        let ground_down_m = match (self.ground_down_m, self.ground_altitude_m) {
            (Some(d), None) => d,
            (None, Some(alt)) => {
                home.ok_or(RequestError::Needs("ground_altitude_m", "home"))?
                    .0
                    .altitude_m
                    - alt
            }
            _ => return Err(RequestError::OneOf("ground_down_m", "ground_altitude_m")),
        };
        let ned_from_body = match self.attitude {
            Attitude::Euler {
                roll_deg,
                pitch_deg,
                yaw_deg,
            } => ned_from_body_euler(
                roll_deg.to_radians(),
                pitch_deg.to_radians(),
                yaw_deg.to_radians(),
            ),
            Attitude::Quaternion {
                quaternion_wxyz: [w, x, y, z],
            } => {
                let q = Quaternion::new(w, x, y, z);
                if !(q.norm() > 0.5 && q.norm() < 1.5) {
                    return Err(RequestError::NotAnAttitude(q.norm()));
                }
                UnitQuaternion::from_quaternion(q)
            }
        };
        let [mr, mp, my] = self.mount_rpy_deg.map(f64::to_radians);
        let geolocator = Geolocator {
            camera: cameras.get(self)?,
            mount: Mount {
                body_from_base: UnitQuaternion::from_euler_angles(mr, mp, my),
                lever_arm_in_body_m: Vector3::from(self.lever_arm_m),
            },
            ground: Ground::Flat {
                down_m: ground_down_m,
            },
            horizon_margin_rad: self.horizon_margin_deg.to_radians(),
        };
        let pose = Pose {
            position_ned_m: position,
            ned_from_body,
            velocity_ned_m_s: Vector3::from(self.velocity_ned_m_s),
            body_rates_rad_s: Vector3::from(self.body_rates_deg_s.map(f64::to_radians)),
            joints: GimbalJoints {
                yaw_rad: self.gimbal.yaw_deg.to_radians(),
                tilt_rad: self.gimbal.tilt_deg.to_radians(),
            },
            gimbal_roll_rad: 0.0,
            joint_rates_rad_s: (
                self.gimbal.yaw_rate_deg_s.to_radians(),
                self.gimbal.tilt_rate_deg_s.to_radians(),
            ),
        };
        let fix = geolocator.locate(Vector2::from(self.pixel), &pose)?;
        let wgs84 = home.map(|h| h.to_wgs84(&fix.point_ned_m));
        Ok(Located { fix, wgs84 })
    }
}
