//! Detections to observations, pure: the platform's pose at each frame's capture time from
//! histories of the autopilot's states (slerp for attitude, linear for the rest), then paper
//! eqs 4-9 through `trackdrop_geometry::Geolocator`. A detection newer than the latest state
//! waits for the states to catch up, for at most `max_wait_ns`.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use trackdrop_config::{require, Invalid, ServiceConfig};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_geometry::ground::Ground;
use trackdrop_geometry::history::{History, HistoryError, Interpolate};
use trackdrop_geometry::{
    calibration, CameraModel, GeolocateError, Geolocator, GimbalJoints, Mount, Pose,
};
use trackdrop_messages::{Detections, GimbalState, Observation, PlatformFeatures, UavState};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// An OpenCV calibration file; without one, an ideal pinhole of `focal_px`.
    pub calibration: Option<PathBuf>,
    pub width_px: u32,
    pub height_px: u32,
    pub focal_px: f64,
}

impl CameraConfig {
    /// The camera this describes, the text of the calibration file it names (if any) got from
    /// `read`.
    pub fn model(
        &self,
        read: impl FnOnce(&Path) -> std::io::Result<String>,
    ) -> Result<CameraModel, LocateError> {
        match &self.calibration {
            Some(path) => calibration::from_file(path, Some((self.width_px, self.height_px)), read)
                .map_err(|e| LocateError::Camera(e.to_string())),
            None => CameraModel::ideal(self.focal_px, self.width_px, self.height_px)
                .map_err(|e| LocateError::Camera(e.to_string())),
        }
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            calibration: None,
            width_px: 640,
            height_px: 480,
            focal_px: 500.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocateConfig {
    pub camera: CameraConfig,
    pub mount: Mount,
    /// Flat ground at this down coordinate of the local frame.
    pub ground_down_m: f64,
    /// Rays flatter than this above the horizon are refused.
    pub horizon_margin_deg: f64,
    /// How much state history is kept.
    pub history_s: f64,
    /// How long a detection may wait for the states to cover its time.
    pub max_wait_s: f64,
    /// The local frame's origin; without it, derived from the first state with a GPS fix.
    pub home: Option<Wgs84>,
}

impl ServiceConfig for LocateConfig {
    fn resolve(&mut self, base: &std::path::Path) {
        self.camera.calibration = self.camera.calibration.as_ref().map(|c| base.join(c));
    }

    fn validate(&self) -> Result<(), Invalid> {
        for (key, v) in [
            ("history_s", self.history_s),
            ("max_wait_s", self.max_wait_s),
        ] {
            require(v > 0.0 && v <= 60.0, key, v, "is outside (0, 60] s")?;
        }
        require(
            (0.0..45.0).contains(&self.horizon_margin_deg),
            "horizon_margin_deg",
            self.horizon_margin_deg,
            "is outside [0, 45)",
        )
    }
}

impl Default for LocateConfig {
    fn default() -> Self {
        Self {
            camera: CameraConfig::default(),
            mount: Mount::default(),
            ground_down_m: 0.0,
            horizon_margin_deg: 2.0,
            history_s: 2.0,
            max_wait_s: 0.25,
            home: None,
        }
    }
}

/// A platform state that does not enter the history, and why.
#[derive(Debug, thiserror::Error)]
pub enum StateRejected {
    #[error("a state with a NaN or infinite field")]
    NotFinite,
    #[error("an attitude quaternion of norm {0:.3} is not a rotation")]
    NotARotation(f64),
    /// A stamp this far ahead of the clock would shut out every later state as out of order.
    #[error("a state stamped {ahead_ms} ms in the future")]
    FromTheFuture { ahead_ms: u64 },
    #[error(transparent)]
    History(#[from] HistoryError),
}

/// A state stamped further ahead of the receiver's clock than this is refused.
const MAX_AHEAD_NS: u64 = 500_000_000;

fn not_from_the_future(stamp_ns: u64, now_ns: u64) -> Result<(), StateRejected> {
    match stamp_ns.checked_sub(now_ns) {
        Some(ahead) if ahead > MAX_AHEAD_NS => Err(StateRejected::FromTheFuture {
            ahead_ms: ahead / 1_000_000,
        }),
        _ => Ok(()),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LocateError {
    #[error("camera: {0}")]
    Camera(String),
    #[error("no platform state covers the frame: {0}")]
    NoPose(#[from] HistoryError),
    #[error(transparent)]
    Geolocate(#[from] GeolocateError),
    #[error("waited too long for the platform state")]
    Stale,
}

/// The vehicle's state as interpolated.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Body {
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
    rates: Vector3<f64>,
}

impl Interpolate for Body {
    fn interpolate(&self, other: &Self, f: f64) -> Self {
        Body {
            position: self.position.lerp(&other.position, f),
            velocity: self.velocity.lerp(&other.velocity, f),
            attitude: self.attitude.interpolate(&other.attitude, f),
            rates: self.rates.lerp(&other.rates, f),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Gimbal {
    joints: GimbalJoints,
    /// The roll joint, about the optical axis.
    roll_rad: f64,
    rates: (f64, f64),
}

impl Interpolate for Gimbal {
    fn interpolate(&self, other: &Self, f: f64) -> Self {
        Gimbal {
            joints: self.joints.interpolate(&other.joints, f),
            roll_rad: self.roll_rad + (other.roll_rad - self.roll_rad) * f,
            rates: (
                self.rates.0 + (other.rates.0 - self.rates.0) * f,
                self.rates.1 + (other.rates.1 - self.rates.1) * f,
            ),
        }
    }
}

pub struct Locator {
    geolocator: Geolocator,
    body: History<Body>,
    gimbal: History<Gimbal>,
    home: Option<Home>,
    waiting: VecDeque<(u64, Detections)>,
    max_wait_ns: u64,
}

impl Locator {
    /// The locator `config` describes, the text of the calibration file it names (if any) got
    /// from `read`.
    pub fn new(
        config: &LocateConfig,
        read: impl FnOnce(&Path) -> std::io::Result<String>,
    ) -> Result<Self, LocateError> {
        let camera = config.camera.model(read)?;
        // States come at up to 100 Hz.
        let capacity = (config.history_s * 100.0).ceil() as usize + 2;
        Ok(Self {
            geolocator: Geolocator {
                camera,
                mount: config.mount,
                ground: Ground::Flat {
                    down_m: config.ground_down_m,
                },
                horizon_margin_rad: config.horizon_margin_deg.to_radians(),
            },
            body: History::new(capacity),
            gimbal: History::new(capacity),
            home: config.home.map(Home),
            waiting: VecDeque::new(),
            max_wait_ns: (config.max_wait_s * 1e9) as u64,
        })
    }

    /// A UAV state received at `now_ns`, checked before it can become a pose or the home.
    pub fn add_uav(&mut self, s: &UavState, now_ns: u64) -> Result<(), StateRejected> {
        let numbers = s
            .position_ned_m
            .iter()
            .chain(&s.velocity_ned_m_s)
            .chain(&s.ned_from_body_wxyz)
            .chain(&s.body_rates_rad_s)
            .chain([&s.latitude_deg, &s.longitude_deg, &s.altitude_amsl_m]);
        if !numbers.into_iter().all(|v| v.is_finite()) {
            return Err(StateRejected::NotFinite);
        }
        let norm = s
            .ned_from_body_wxyz
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        if (norm - 1.0).abs() > 0.01 {
            return Err(StateRejected::NotARotation(norm));
        }
        not_from_the_future(s.header.stamp_ns, now_ns)?;
        let [w, x, y, z] = s.ned_from_body_wxyz;
        let body = Body {
            position: s.position_ned_m.into(),
            velocity: s.velocity_ned_m_s.into(),
            attitude: UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
            rates: s.body_rates_rad_s.into(),
        };
        if self.home.is_none() && (s.latitude_deg != 0.0 || s.longitude_deg != 0.0) {
            // The origin is where the state's NED position says the vehicle is not.
            let here = Home(Wgs84 {
                latitude_deg: s.latitude_deg,
                longitude_deg: s.longitude_deg,
                altitude_m: s.altitude_amsl_m,
            });
            self.home = Some(Home(here.to_wgs84(&-body.position)));
        }
        Ok(self.body.push(s.header.stamp_ns, body)?)
    }

    /// A gimbal state received at `now_ns`.
    pub fn add_gimbal(&mut self, g: &GimbalState, now_ns: u64) -> Result<(), StateRejected> {
        let numbers = [
            g.yaw_rad,
            g.tilt_rad,
            g.roll_rad,
            g.yaw_rate_rad_s,
            g.tilt_rate_rad_s,
        ];
        if !numbers.iter().all(|v| v.is_finite()) {
            return Err(StateRejected::NotFinite);
        }
        not_from_the_future(g.header.stamp_ns, now_ns)?;
        Ok(self.gimbal.push(
            g.header.stamp_ns,
            Gimbal {
                joints: GimbalJoints {
                    yaw_rad: g.yaw_rad,
                    tilt_rad: g.tilt_rad,
                },
                roll_rad: g.roll_rad,
                rates: (g.yaw_rate_rad_s, g.tilt_rate_rad_s),
            },
        )?)
    }

    /// Queues a frame's detections, received at `now_ns`.
    pub fn add_detections(&mut self, d: Detections, now_ns: u64) {
        self.waiting.push_back((now_ns, d));
    }

    fn pose_at(&self, t: u64) -> Result<Pose, HistoryError> {
        let b = self.body.at(t)?;
        let g = self.gimbal.at(t)?;
        Ok(Pose {
            position_ned_m: b.position,
            ned_from_body: b.attitude,
            velocity_ned_m_s: b.velocity,
            body_rates_rad_s: b.rates,
            joints: g.joints,
            gimbal_roll_rad: g.roll_rad,
            joint_rates_rad_s: g.rates,
        })
    }

    /// The observations of every queued frame whose pose is known now, and the frames given
    /// up on.
    pub fn ready(&mut self, now_ns: u64) -> Vec<Result<Vec<Observation>, LocateError>> {
        let mut out = Vec::new();
        while let Some((received_ns, frame)) = self.waiting.front() {
            let t = frame.header.stamp_ns;
            match self.pose_at(t) {
                Ok(pose) => {
                    let frame = *frame;
                    self.waiting.pop_front();
                    let (found, failed) = self.locate_all(&frame, &pose);
                    out.push(Ok(found));
                    // A box that cannot be cast (off the image, NaN, above the horizon) is
                    // counted, never dropped in silence.
                    out.extend(failed.into_iter().map(|e| Err(e.into())));
                }
                // Newer than the states: wait for them, unless it has waited long enough.
                Err(HistoryError::NotCovered { latest_ns, .. }) if t > latest_ns => {
                    if now_ns.saturating_sub(*received_ns) <= self.max_wait_ns {
                        break;
                    }
                    self.waiting.pop_front();
                    out.push(Err(LocateError::Stale));
                }
                Err(HistoryError::Empty)
                    if now_ns.saturating_sub(*received_ns) <= self.max_wait_ns =>
                {
                    break
                }
                Err(e) => {
                    self.waiting.pop_front();
                    out.push(Err(e.into()));
                }
            }
        }
        out
    }

    /// The frame's boxes cast to the ground, and why the others could not be.
    fn locate_all(
        &self,
        frame: &Detections,
        pose: &Pose,
    ) -> (Vec<Observation>, Vec<GeolocateError>) {
        let (mut out, mut failed) = (Vec::new(), Vec::new());
        for d in frame.detections.iter() {
            let pixel = Vector2::new(f64::from(d.centre_px[0]), f64::from(d.centre_px[1]));
            let fix = match self.geolocator.locate(pixel, pose) {
                Ok(fix) => fix,
                Err(e) => {
                    failed.push(e);
                    continue;
                }
            };
            let wgs = self.home.map(|h| h.to_wgs84(&fix.point_ned_m));
            let f = fix.features;
            let mut o = Observation {
                frame_seq: frame.frame_seq,
                point_ned_m: fix.point_ned_m.into(),
                camera_ned_m: fix.camera_position_ned_m.into(),
                latitude_deg: wgs.map_or(f64::NAN, |w| w.latitude_deg),
                longitude_deg: wgs.map_or(f64::NAN, |w| w.longitude_deg),
                altitude_amsl_m: wgs.map_or(f64::NAN, |w| w.altitude_m),
                features: PlatformFeatures {
                    pitch_rate_rad_s: f.pitch_rate_rad_s,
                    gimbal_rate_rad_s: f.gimbal_rate_rad_s,
                    height_m: f.height_m,
                    los_elevation_rad: f.los_elevation_rad,
                    ground_speed_m_s: f.ground_speed_m_s,
                },
                confidence: d.confidence,
                class_id: d.class_id,
                ..Default::default()
            };
            o.header.stamp_ns = frame.header.stamp_ns;
            out.push(o);
        }
        (out, failed)
    }
}

#[cfg(test)]
mod tests;
