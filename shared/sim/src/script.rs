//! What flies the vehicle and points the gimbal when no pipeline does: a scripted mission of
//! setpoint legs (the autopilot's AUTO mode) and a gimbal script. The data-collection scenarios
//! use them in place of the stack; an engagement hands over to guided commands.

use serde::{Deserialize, Serialize};
use trackdrop_control::Rates;
use trackdrop_geometry::frames::wrap_pi;
use trackdrop_geometry::GimbalJoints;

use crate::vehicle::Setpoint;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Leg {
    pub setpoint: Setpoint,
    pub duration_s: f64,
}

/// Legs flown one after the other; after the last, the vehicle holds.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Mission(pub Vec<Leg>);

impl Mission {
    pub fn setpoint_at(&self, t_s: f64) -> Setpoint {
        let mut start = 0.0;
        for leg in &self.0 {
            if t_s < start + leg.duration_s {
                return leg.setpoint;
            }
            start += leg.duration_s;
        }
        Setpoint::Hold
    }
}

/// How the gimbal is driven when nothing commands it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GimbalScript {
    /// Rates of zero.
    #[default]
    Hold,
    /// Constant rates.
    Rates { yaw_rad_s: f64, tilt_rad_s: f64 },
    /// Keeps the true target in view (as the paper's operator did while collecting data), with
    /// a circular scan around it that makes the gimbal rate w_g.
    LookAt {
        gain_per_s: f64,
        scan_amplitude_rad: f64,
        scan_frequency_hz: f64,
    },
}

impl GimbalScript {
    /// The rate command at `t_s` for a gimbal at `current` that would point at the target
    /// with `toward_target`.
    pub fn command(&self, t_s: f64, current: GimbalJoints, toward_target: GimbalJoints) -> Rates {
        match *self {
            GimbalScript::Hold => Rates::default(),
            GimbalScript::Rates {
                yaw_rad_s,
                tilt_rad_s,
            } => Rates {
                yaw_rad_s,
                tilt_rad_s,
            },
            GimbalScript::LookAt {
                gain_per_s,
                scan_amplitude_rad: a,
                scan_frequency_hz,
            } => {
                let w = std::f64::consts::TAU * scan_frequency_hz;
                let (s, c) = (w * t_s).sin_cos();
                // Feed forward the scan's rate, feed back the error to the scanned aim point.
                Rates {
                    yaw_rad_s: a * w * c
                        + gain_per_s * wrap_pi(toward_target.yaw_rad + a * s - current.yaw_rad),
                    tilt_rad_s: -a * w * s
                        + gain_per_s * (toward_target.tilt_rad + a * c - current.tilt_rad),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    #[test]
    fn legs_follow_each_other_and_the_vehicle_holds_after_the_last() {
        let v = |x: f64| Setpoint::Velocity {
            velocity_ned_m_s: Vector3::new(x, 0.0, 0.0),
            yaw_rad: None,
        };
        let mission = Mission(vec![
            Leg {
                setpoint: v(1.0),
                duration_s: 2.0,
            },
            Leg {
                setpoint: v(2.0),
                duration_s: 3.0,
            },
        ]);
        assert_eq!(mission.setpoint_at(0.0), v(1.0));
        assert_eq!(mission.setpoint_at(2.0), v(2.0));
        assert_eq!(mission.setpoint_at(4.99), v(2.0));
        assert_eq!(mission.setpoint_at(5.0), Setpoint::Hold);
    }

    #[test]
    fn on_the_aim_point_the_look_at_script_commands_the_scans_rate() {
        let script = GimbalScript::LookAt {
            gain_per_s: 2.0,
            scan_amplitude_rad: 0.1,
            scan_frequency_hz: 0.5,
        };
        let toward = GimbalJoints {
            yaw_rad: 0.4,
            tilt_rad: 0.6,
        };
        let t = 0.3;
        let w = std::f64::consts::PI;
        let on_aim = GimbalJoints {
            yaw_rad: 0.4 + 0.1 * (w * t).sin(),
            tilt_rad: 0.6 + 0.1 * (w * t).cos(),
        };
        let rates = script.command(t, on_aim, toward);
        assert!((rates.yaw_rad_s - 0.1 * w * (w * t).cos()).abs() < 1e-12);
        assert!((rates.tilt_rad_s + 0.1 * w * (w * t).sin()).abs() < 1e-12);
    }
}
