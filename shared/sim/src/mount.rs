//! The autopilot's mount controller: how a rate or angle target becomes what the gimbal's
//! servos are driven to. Two kinds, chosen by the scenario:
//!
//! - the simulator's rate servo (the default): joint rates go to the servos as they are;
//! - ArduPilot's servo mount (`MNT1_TYPE 1`): a pitch rate moves an earth-frame pitch target
//!   and a yaw rate a body-frame yaw target (`AP_Mount_Backend::update_angle_target_from_rate`,
//!   limited to MNT1_PITCH_MIN/MAX), an angle target sets them; each update the servos are set
//!   to those targets less the vehicle's roll and pitch rotated to the mount's yaw, roll
//!   levelled (`AP_Mount_Servo::update_angle_outputs`). ArduPilot then reports the body-frame
//!   servo angles beside flags 44, with NaN rates (the MAVLink face does that part).

use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};
use trackdrop_control::Rates;
use trackdrop_geometry::frames::wrap_pi;
use trackdrop_geometry::GimbalJoints;

/// Which mount controller the autopilot runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MountKind {
    #[default]
    RateServo,
    ArdupilotServo,
}

/// What the mount is asked for, in its own conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MountInput {
    /// Rate servo: joint rates. ArduPilot: yaw rate in the body frame, pitch rate in the
    /// earth frame.
    Rates(Rates),
    /// Joint angles for the rate servo; for ArduPilot, yaw in the body frame and the tilt from
    /// nadir of an earth-frame pitch.
    Angles(GimbalJoints),
}

/// What the servos are driven by: rates for yaw and tilt (the rate-commanded servo model) and
/// the roll joint's angle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoDrive {
    pub rates: Rates,
    pub roll_rad: f64,
}

/// ArduPilot's MNT1_PITCH_MIN/MAX as the recording's parameters set them: -90..20 degrees.
const PITCH_MIN_RAD: f64 = -std::f64::consts::FRAC_PI_2;
const PITCH_MAX_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;
/// How hard a servo's position loop follows its demand, as a rate per unit of error.
const FOLLOW_GAIN_PER_S: f64 = 20.0;
/// How quickly the rate servo turns toward an angle target.
const ANGLE_GAIN_PER_S: f64 = 4.0;

/// ArduPilot's targets: earth-frame pitch, body-frame yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Targets {
    pitch_ef_rad: f64,
    yaw_bf_rad: f64,
    at_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    kind: MountKind,
    targets: Option<Targets>,
}

/// The vehicle's lean (roll, pitch) as the mount at `yaw_bf` sees it: ArduPilot's
/// `Vector2f::rotate(-yaw)` of the AHRS roll and pitch.
fn lean(yaw_bf: f64, ned_from_body: &UnitQuaternion<f64>) -> (f64, f64) {
    let (roll, pitch, _) = ned_from_body.euler_angles();
    let (s, c) = yaw_bf.sin_cos();
    (roll * c + pitch * s, -roll * s + pitch * c)
}

impl Mount {
    pub fn new(kind: MountKind) -> Self {
        Self {
            kind,
            targets: None,
        }
    }

    /// The drive for `input` at `now_s`, from the joints `current` on a body at
    /// `ned_from_body`.
    pub fn drive(
        &mut self,
        input: MountInput,
        current: GimbalJoints,
        ned_from_body: &UnitQuaternion<f64>,
        now_s: f64,
    ) -> ServoDrive {
        match self.kind {
            MountKind::RateServo => ServoDrive {
                rates: match input {
                    MountInput::Rates(rates) => rates,
                    MountInput::Angles(joints) => Rates {
                        yaw_rad_s: ANGLE_GAIN_PER_S * wrap_pi(joints.yaw_rad - current.yaw_rad),
                        tilt_rad_s: ANGLE_GAIN_PER_S * (joints.tilt_rad - current.tilt_rad),
                    },
                },
                roll_rad: 0.0,
            },
            MountKind::ArdupilotServo => self.ardupilot(input, current, ned_from_body, now_s),
        }
    }

    fn ardupilot(
        &mut self,
        input: MountInput,
        current: GimbalJoints,
        ned_from_body: &UnitQuaternion<f64>,
        now_s: f64,
    ) -> ServoDrive {
        // Until told otherwise the targets are where the servos are.
        let mut targets = self.targets.unwrap_or_else(|| {
            let (_, lean_pitch) = lean(current.yaw_rad, ned_from_body);
            Targets {
                pitch_ef_rad: current.tilt_rad - std::f64::consts::FRAC_PI_2 + lean_pitch,
                yaw_bf_rad: current.yaw_rad,
                at_s: now_s,
            }
        });
        let dt_s = (now_s - targets.at_s).max(0.0);
        match input {
            MountInput::Rates(rates) => {
                targets.pitch_ef_rad += rates.tilt_rad_s * dt_s;
                targets.yaw_bf_rad = wrap_pi(targets.yaw_bf_rad + rates.yaw_rad_s * dt_s);
            }
            MountInput::Angles(joints) => {
                targets.pitch_ef_rad = joints.tilt_rad - std::f64::consts::FRAC_PI_2;
                targets.yaw_bf_rad = joints.yaw_rad;
            }
        }
        targets.pitch_ef_rad = targets.pitch_ef_rad.clamp(PITCH_MIN_RAD, PITCH_MAX_RAD);
        targets.at_s = now_s;
        self.targets = Some(targets);
        // Earth-frame roll 0 and pitch target, less the lean.
        let (lean_roll, lean_pitch) = lean(targets.yaw_bf_rad, ned_from_body);
        let tilt_demand = targets.pitch_ef_rad - lean_pitch + std::f64::consts::FRAC_PI_2;
        ServoDrive {
            rates: Rates {
                yaw_rad_s: FOLLOW_GAIN_PER_S * wrap_pi(targets.yaw_bf_rad - current.yaw_rad),
                tilt_rad_s: FOLLOW_GAIN_PER_S * (tilt_demand - current.tilt_rad),
            },
            roll_rad: -lean_roll,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ardupilot() -> Mount {
        Mount::new(MountKind::ArdupilotServo)
    }

    #[test]
    fn the_servo_mount_levels_pitch_and_roll_against_the_vehicles_lean() {
        let mut mount = ardupilot();
        let level = UnitQuaternion::identity();
        let joints = GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 0.7,
        };
        mount.drive(MountInput::Angles(joints), joints, &level, 0.0);
        // The nose pitches down 0.2 rad: the tilt servo raises the camera by as much.
        let nose_down = UnitQuaternion::from_euler_angles(0.0, -0.2, 0.0);
        let drive = mount.drive(
            MountInput::Rates(Rates::default()),
            joints,
            &nose_down,
            0.01,
        );
        assert!((drive.rates.tilt_rad_s - FOLLOW_GAIN_PER_S * 0.2).abs() < 1e-12);
        assert_eq!(drive.roll_rad, 0.0);
        // Looking right, a roll to the right is a pitch of the camera, and the roll servo
        // levels a roll seen along the nose.
        let right = GimbalJoints {
            yaw_rad: std::f64::consts::FRAC_PI_2,
            tilt_rad: 0.7,
        };
        let mut mount = ardupilot();
        mount.drive(MountInput::Angles(right), right, &level, 0.0);
        let rolled = UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0);
        let drive = mount.drive(MountInput::Rates(Rates::default()), right, &rolled, 0.01);
        assert!((drive.rates.tilt_rad_s - FOLLOW_GAIN_PER_S * 0.1).abs() < 1e-9);
        let mut ahead = ardupilot();
        ahead.drive(MountInput::Angles(joints), joints, &level, 0.0);
        assert!(
            (ahead
                .drive(MountInput::Rates(Rates::default()), joints, &rolled, 0.01)
                .roll_rad
                + 0.1)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn a_pitch_rate_moves_the_earth_frame_target_within_the_pitch_limits() {
        let mut mount = ardupilot();
        let level = UnitQuaternion::identity();
        let joints = GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 1.0,
        };
        let rates = MountInput::Rates(Rates {
            yaw_rad_s: 0.3,
            tilt_rad_s: -0.2,
        });
        mount.drive(rates, joints, &level, 0.0);
        let drive = mount.drive(rates, joints, &level, 1.0);
        // A second of -0.2 rad/s earth pitch and 0.3 rad/s yaw, followed by the servos.
        assert!((drive.rates.tilt_rad_s - FOLLOW_GAIN_PER_S * -0.2).abs() < 1e-12);
        assert!((drive.rates.yaw_rad_s - FOLLOW_GAIN_PER_S * 0.3).abs() < 1e-12);
        // Far above the limit: held at 20 degrees above the horizon.
        let up = MountInput::Rates(Rates {
            yaw_rad_s: 0.0,
            tilt_rad_s: 1.0,
        });
        let drive = mount.drive(up, joints, &level, 10.0);
        let tilt_demand = joints.tilt_rad + drive.rates.tilt_rad_s / FOLLOW_GAIN_PER_S;
        assert!((tilt_demand - (PITCH_MAX_RAD + std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
    }

    #[test]
    fn the_rate_servo_passes_joint_rates_on() {
        let mut mount = Mount::new(MountKind::RateServo);
        let rates = Rates {
            yaw_rad_s: 0.1,
            tilt_rad_s: 0.2,
        };
        let pitched = UnitQuaternion::from_euler_angles(0.0, 0.3, 0.0);
        let drive = mount.drive(
            MountInput::Rates(rates),
            GimbalJoints::default(),
            &pitched,
            0.0,
        );
        assert_eq!(
            drive,
            ServoDrive {
                rates,
                roll_rad: 0.0
            }
        );
    }
}
