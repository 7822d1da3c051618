//! Ground targets with scripted motion, in closed form so that truth is exact at any time, and
//! with the size and colour the camera renders them in.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use trackdrop_config::{require, require_positive, Invalid};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "motion", rename_all = "snake_case", deny_unknown_fields)]
pub enum TargetMotion {
    Stopped {
        at_ned_m: Vector3<f64>,
    },
    ConstantVelocity {
        start_ned_m: Vector3<f64>,
        velocity_ned_m_s: Vector3<f64>,
    },
    /// Constant velocity plus a sideways sway `amplitude sin(2 pi t / period)`.
    Weaving {
        start_ned_m: Vector3<f64>,
        velocity_ned_m_s: Vector3<f64>,
        amplitude_m: f64,
        period_s: f64,
    },
    /// A circle of `radius_m` at `speed_m_s`, from `start_ned_m` heading east and turning
    /// toward north.
    Turning {
        start_ned_m: Vector3<f64>,
        radius_m: f64,
        speed_m_s: f64,
    },
    /// From rest, constant acceleration.
    Accelerating {
        start_ned_m: Vector3<f64>,
        acceleration_ned_m_s2: Vector3<f64>,
    },
}

impl TargetMotion {
    /// Says which value cannot describe a motion (the key, then why).
    pub fn validate(&self) -> Result<(), Invalid> {
        match *self {
            TargetMotion::Weaving {
                amplitude_m,
                period_s,
                ..
            } => {
                require_positive(&[("period_s", period_s)])?;
                // Its sign says to which side the weave starts.
                require(
                    amplitude_m.is_finite(),
                    "amplitude_m",
                    amplitude_m,
                    "must be a number",
                )
            }
            TargetMotion::Turning {
                radius_m,
                speed_m_s,
                ..
            } => require_positive(&[("radius_m", radius_m), ("speed_m_s", speed_m_s)]),
            _ => Ok(()),
        }
    }
}

/// A box on the ground as the camera sees it: its footprint and its colour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Appearance {
    /// Length along its heading, width across.
    #[serde(default = "Appearance::car_size")]
    pub size_m: [f64; 2],
    /// 8-bit blue, green, red.
    pub colour_bgr: [u8; 3],
}

impl Appearance {
    fn car_size() -> [f64; 2] {
        [1.5, 1.0]
    }

    /// The footprint's corners at `centre_ned_m`, its length along `heading_rad`.
    pub fn corners_ned_m(
        &self,
        centre_ned_m: &Vector3<f64>,
        heading_rad: f64,
    ) -> [Vector3<f64>; 4] {
        let along =
            Vector3::new(heading_rad.cos(), heading_rad.sin(), 0.0) * (0.5 * self.size_m[0]);
        let across =
            Vector3::new(-heading_rad.sin(), heading_rad.cos(), 0.0) * (0.5 * self.size_m[1]);
        [
            centre_ned_m + along + across,
            centre_ned_m + along - across,
            centre_ned_m - along - across,
            centre_ned_m - along + across,
        ]
    }
}

/// The target: how it moves and what it looks like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    pub motion: TargetMotion,
    pub appearance: Appearance,
}

/// Something else on the ground that a detector might take for the target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Distractor {
    pub at_ned_m: Vector3<f64>,
    #[serde(default)]
    pub heading_rad: f64,
    pub appearance: Appearance,
}

impl TargetMotion {
    /// Where it points at `t`: along its velocity, or its last one when it stands.
    pub fn heading_at(&self, t: f64) -> f64 {
        let (_, v) = self.at(t);
        if v.xy().norm() > 1e-6 {
            return v.y.atan2(v.x);
        }
        match *self {
            TargetMotion::ConstantVelocity {
                velocity_ned_m_s: v,
                ..
            }
            | TargetMotion::Weaving {
                velocity_ned_m_s: v,
                ..
            } => v.y.atan2(v.x),
            TargetMotion::Accelerating {
                acceleration_ned_m_s2: a,
                ..
            } => a.y.atan2(a.x),
            TargetMotion::Turning { .. } => std::f64::consts::FRAC_PI_2,
            TargetMotion::Stopped { .. } => 0.0,
        }
    }

    /// Position and velocity at `t` seconds.
    pub fn at(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        match *self {
            TargetMotion::Stopped { at_ned_m } => (at_ned_m, Vector3::zeros()),
            TargetMotion::ConstantVelocity {
                start_ned_m,
                velocity_ned_m_s,
            } => (start_ned_m + velocity_ned_m_s * t, velocity_ned_m_s),
            TargetMotion::Weaving {
                start_ned_m,
                velocity_ned_m_s,
                amplitude_m,
                period_s,
            } => {
                let side = Vector3::new(-velocity_ned_m_s.y, velocity_ned_m_s.x, 0.0)
                    .try_normalize(1e-9)
                    .unwrap_or(Vector3::y());
                let w = std::f64::consts::TAU / period_s;
                (
                    start_ned_m + velocity_ned_m_s * t + side * (amplitude_m * (w * t).sin()),
                    velocity_ned_m_s + side * (amplitude_m * w * (w * t).cos()),
                )
            }
            TargetMotion::Turning {
                start_ned_m,
                radius_m,
                speed_m_s,
            } => {
                let a = speed_m_s / radius_m * t;
                (
                    start_ned_m + Vector3::new(radius_m * (1.0 - a.cos()), radius_m * a.sin(), 0.0),
                    Vector3::new(speed_m_s * a.sin(), speed_m_s * a.cos(), 0.0),
                )
            }
            TargetMotion::Accelerating {
                start_ned_m,
                acceleration_ned_m_s2,
            } => (
                start_ned_m + acceleration_ned_m_s2 * (0.5 * t * t),
                acceleration_ned_m_s2 * t,
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_motions_velocity_is_the_derivative_of_its_position() {
        let o = Vector3::new(1.0, 2.0, 0.0);
        let motions = [
            TargetMotion::Stopped { at_ned_m: o },
            TargetMotion::ConstantVelocity {
                start_ned_m: o,
                velocity_ned_m_s: Vector3::new(1.0, 0.5, 0.0),
            },
            TargetMotion::Weaving {
                start_ned_m: o,
                velocity_ned_m_s: Vector3::new(2.0, 0.0, 0.0),
                amplitude_m: 1.5,
                period_s: 6.0,
            },
            TargetMotion::Turning {
                start_ned_m: o,
                radius_m: 10.0,
                speed_m_s: 3.0,
            },
            TargetMotion::Accelerating {
                start_ned_m: o,
                acceleration_ned_m_s2: Vector3::new(0.3, -0.2, 0.0),
            },
        ];
        let h = 1e-6;
        for m in motions {
            for t in [0.0, 1.3, 7.9] {
                let numeric =
                    (m.at(t + h).0 - m.at((t - h).max(0.0)).0) / if t == 0.0 { h } else { 2.0 * h };
                assert!((numeric - m.at(t).1).norm() < 1e-5, "{m:?} at {t}");
            }
        }
    }

    #[test]
    fn the_turn_keeps_its_radius_and_speed() {
        let m = TargetMotion::Turning {
            start_ned_m: Vector3::zeros(),
            radius_m: 10.0,
            speed_m_s: 3.0,
        };
        for t in [0.0, 2.0, 11.0] {
            let (p, v) = m.at(t);
            assert!(((p - Vector3::new(10.0, 0.0, 0.0)).norm() - 10.0).abs() < 1e-9);
            assert!((v.norm() - 3.0).abs() < 1e-12);
        }
    }
}
