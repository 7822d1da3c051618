//! What the gimbal should do now, pure: with a confirmed, fresh primary track, the paper's
//! damped-Jacobian controller (eqs 23-29) on the track's position predicted to now, projected
//! onto the tracking plane from the gimbal base's pose; without one, hold still or sweep a
//! search pattern.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use trackdrop_config::{require_non_negative, require_positive, Invalid, ServiceConfig};
use trackdrop_control::projection::{project, BasePose, ProjectionError};
use trackdrop_control::{Controller, DampedJacobian, Rates, TrackingInput, TrackingPlane};
use trackdrop_geometry::frames::wrap_pi;
use trackdrop_geometry::{GimbalJoints, Mount};
use trackdrop_messages::{GimbalMode, GimbalState, TrackStatus, Tracks, UavState};

/// Without a target: hold, or sweep the yaw joint back and forth at a fixed tilt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum WhenLost {
    Hold,
    Search {
        tilt_deg: f64,
        half_width_deg: f64,
        rate_deg_s: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointingConfig {
    pub controller: DampedJacobian,
    /// The paper's L.
    pub plane_distance_m: f64,
    pub mount: Mount,
    /// A track or state older than this is not steered by.
    pub max_age_s: f64,
    pub when_lost: WhenLost,
}

impl Default for PointingConfig {
    fn default() -> Self {
        Self {
            controller: DampedJacobian {
                kp_per_s: 2.0,
                max_speed_m_s: 20.0,
                damping_m: 1.0,
                max_rate_rad_s: 0.5,
            },
            plane_distance_m: 10.0,
            mount: Mount::default(),
            max_age_s: 0.5,
            when_lost: WhenLost::Search {
                tilt_deg: 45.0,
                half_width_deg: 60.0,
                rate_deg_s: 15.0,
            },
        }
    }
}

impl ServiceConfig for PointingConfig {
    fn validate(&self) -> Result<(), Invalid> {
        let c = &self.controller;
        let positive = [
            ("controller.kp_per_s", c.kp_per_s),
            ("controller.max_speed_m_s", c.max_speed_m_s),
            ("controller.max_rate_rad_s", c.max_rate_rad_s),
            ("plane_distance_m", self.plane_distance_m),
            ("max_age_s", self.max_age_s),
        ];
        require_positive(&positive)?;
        require_non_negative(&[("controller.damping_m", c.damping_m)])
    }
}

pub struct Pointing {
    config: PointingConfig,
    controller: DampedJacobian,
    last_ns: Option<u64>,
    sweep_sign: f64,
}

impl Pointing {
    pub fn new(config: PointingConfig) -> Self {
        Self {
            controller: config.controller,
            config,
            last_ns: None,
            sweep_sign: 1.0,
        }
    }

    /// The mode and the joint rates at `now_ns`.
    pub fn command(
        &mut self,
        now_ns: u64,
        tracks: Option<&Tracks>,
        uav: Option<&UavState>,
        gimbal: Option<&GimbalState>,
    ) -> (GimbalMode, Rates) {
        let dt_s = self.last_ns.map_or(0.05, |t| {
            (now_ns.saturating_sub(t) as f64 * 1e-9).clamp(1e-3, 0.5)
        });
        self.last_ns = Some(now_ns);
        let max_age_ns = (self.config.max_age_s * 1e9) as u64;
        let fresh = |stamp: u64| now_ns.saturating_sub(stamp) <= max_age_ns;
        let (Some(uav), Some(gimbal)) = (
            uav.filter(|u| fresh(u.header.stamp_ns)),
            gimbal.filter(|g| fresh(g.header.stamp_ns)),
        ) else {
            // Not knowing where the camera points, command nothing.
            return (GimbalMode::Hold, Rates::default());
        };
        let angles = GimbalJoints {
            yaw_rad: gimbal.yaw_rad,
            tilt_rad: gimbal.tilt_rad,
        };
        let target = tracks
            .and_then(Tracks::primary)
            .filter(|t| t.status == TrackStatus::Confirmed && fresh(t.last_update_ns));
        let Some(track) = target else {
            return (GimbalMode::Search, self.lost(angles));
        };
        let [w, x, y, z] = uav.ned_from_body_wxyz;
        let ned_from_body = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let mount = &self.config.mount;
        let ned_from_base = ned_from_body * mount.body_from_base;
        let base = BasePose {
            base_from_ned: ned_from_base.inverse(),
            position_ned_m: Vector3::from(uav.position_ned_m)
                + ned_from_body * mount.lever_arm_in_body_m,
            velocity_ned_m_s: uav.velocity_ned_m_s.into(),
            rates_in_base_rad_s: mount.body_from_base.inverse()
                * Vector3::from(uav.body_rates_rad_s),
        };
        let velocity = Vector3::from(track.velocity_ned_m_s);
        let ahead_s = now_ns.saturating_sub(track.last_update_ns) as f64 * 1e-9;
        let position = Vector3::from(track.position_ned_m) + velocity * ahead_s;
        let plane = TrackingPlane {
            distance_m: self.config.plane_distance_m,
        };
        match project(&plane, &base, &position, &velocity) {
            Ok((point, plane_velocity)) => {
                let input = TrackingInput {
                    angles,
                    target_point_m: point,
                    target_velocity_m_s: plane_velocity,
                    dt_s,
                };
                (GimbalMode::Track, self.controller.command(&plane, &input))
            }
            // At or above the horizon of the base: nothing to steer onto.
            // Near the base's horizon (a steep bank or pitch, a far target) the plane point runs
            // off to infinity; there the joint-space aim has no singularity to fear: use it.
            Err(ProjectionError::NotBelow { .. }) => {
                let los = base.base_from_ned * (position - base.position_ned_m);
                let wanted = GimbalJoints {
                    yaw_rad: los.y.atan2(los.x),
                    tilt_rad: los.xy().norm().atan2(los.z),
                };
                let c = &self.config.controller;
                let limit = |v: f64| v.clamp(-c.max_rate_rad_s, c.max_rate_rad_s);
                (
                    GimbalMode::Track,
                    Rates {
                        yaw_rad_s: limit(c.kp_per_s * wrap_pi(wanted.yaw_rad - angles.yaw_rad)),
                        tilt_rad_s: limit(c.kp_per_s * (wanted.tilt_rad - angles.tilt_rad)),
                    },
                )
            }
            Err(ProjectionError::NotFinite) => (GimbalMode::Hold, Rates::default()),
        }
    }

    fn lost(&mut self, angles: GimbalJoints) -> Rates {
        match self.config.when_lost {
            WhenLost::Hold => Rates::default(),
            WhenLost::Search {
                tilt_deg,
                half_width_deg,
                rate_deg_s,
            } => {
                let half = half_width_deg.to_radians();
                if angles.yaw_rad > half {
                    self.sweep_sign = -1.0;
                } else if angles.yaw_rad < -half {
                    self.sweep_sign = 1.0;
                }
                let rate = rate_deg_s.to_radians();
                Rates {
                    yaw_rad_s: self.sweep_sign * rate,
                    tilt_rad_s: (2.0 * wrap_pi(tilt_deg.to_radians() - angles.tilt_rad))
                        .clamp(-rate, rate),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
