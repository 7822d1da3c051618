//! The gimbal both ways: GIMBAL_DEVICE_ATTITUDE_STATUS into trackdrop's joints (yaw, tilt
//! from nadir, roll), and the joint rates the controller wants into what the mount takes.
//!
//! The status's quaternion is read as the autopilot's mount fills it ([`GimbalAttitude`]),
//! not as its flags alone would say: ArduPilot's servo mount reports flags 44 (roll and pitch
//! lock) beside body-frame servo angles. Its quaternion is ArduPilot's Euler order
//! (`Quaternion::from_euler(roll, pitch, yaw)`, `AP_Mount_Backend.cpp`), so the joints are
//! that order's angles: yaw about the base's down axis, then pitch (tilt = pitch + 90 deg),
//! then roll about the camera's optical axis.
//!
//! Angular velocities may be NaN, which the message definition defines as unknown (ArduPilot
//! sends NaN for all of them); then the joint rates are derived from successive angles on the
//! autopilot's own `time_boot_ms`, a backward difference (half a status period late, 10 ms at
//! 50 Hz). An infinite value or a quaternion that is not a rotation is broken and rejected.

use mavlink::dialects::ardupilotmega::{
    GimbalDeviceFlags, GimbalManagerFlags, MavMessage, GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
    GIMBAL_MANAGER_SET_ATTITUDE_DATA, GIMBAL_MANAGER_SET_PITCHYAW_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use trackdrop_geometry::frames::wrap_pi;
use trackdrop_messages::{GimbalRateCommand, GimbalState};

use crate::profile::{GimbalAttitude, MountConventions, PitchRateFrame, RateMessage};
use crate::streams::MessageKind;
use crate::units::tilt_from_pitch;
use crate::{Rejected, Target};

/// Successive statuses further apart than this do not make a rate (a gap, a stalled link).
const MAX_RATE_BASE_MS: u32 = 1_500;

/// The joints at one status.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Joints {
    time_boot_ms: u32,
    yaw_rad: f64,
    tilt_rad: f64,
    roll_rad: f64,
}

/// Reads gimbal statuses one after another, remembering the last for the rates.
#[derive(Debug, Default)]
pub struct GimbalReader {
    last: Option<Joints>,
    /// The last derived rates (yaw, tilt), kept when two statuses share a timestamp.
    derived: Option<(f64, f64)>,
}

/// A reported rate: NaN is unknown, infinity is broken.
fn reported(rate: f32) -> Result<Option<f64>, Rejected> {
    match rate {
        r if r.is_nan() => Ok(None),
        r if r.is_infinite() => Err(Rejected::NotFinite("GIMBAL_DEVICE_ATTITUDE_STATUS rate")),
        r => Ok(Some(f64::from(r))),
    }
}

fn rotation(q: [f32; 4]) -> Result<UnitQuaternion<f64>, Rejected> {
    let [w, x, y, z] = q.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    if !q.coords.iter().all(|c| c.is_finite()) {
        return Err(Rejected::NotFinite(
            "GIMBAL_DEVICE_ATTITUDE_STATUS quaternion",
        ));
    }
    if (q.norm() - 1.0).abs() > 0.1 {
        return Err(Rejected::NotARotation("GIMBAL_DEVICE_ATTITUDE_STATUS"));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

impl GimbalReader {
    /// The joints from `status`, stamped `stamp_ns` (companion clock). `ned_from_body` is the
    /// vehicle's latest attitude, needed for an earth-frame report only.
    pub fn read(
        &mut self,
        stamp_ns: u64,
        status: &GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
        mount: MountConventions,
        ned_from_body: Option<UnitQuaternion<f64>>,
    ) -> Result<GimbalState, Rejected> {
        let q = rotation(status.q)?;
        let (yaw_rate, tilt_rate) = (
            reported(status.delta_yaw_velocity)?.or(reported(status.angular_velocity_z)?),
            reported(status.angular_velocity_y)?,
        );
        // A mount that sends zeros for rates it does not know: derive them, as for NaN.
        let (yaw_rate, tilt_rate) = match mount.reports_rates {
            true => (yaw_rate, tilt_rate),
            false => (None, None),
        };
        let base_from_mount = match mount.attitude {
            GimbalAttitude::Joints => q,
            GimbalAttitude::Earth => {
                let body = ned_from_body.ok_or(Rejected::NoAttitude)?;
                earth_to_base(q, status, body)
            }
        };
        let (roll, pitch, yaw) = base_from_mount.euler_angles();
        let joints = Joints {
            time_boot_ms: status.time_boot_ms,
            yaw_rad: yaw,
            tilt_rad: tilt_from_pitch(pitch),
            roll_rad: roll,
        };
        let derived = self.derive(joints);
        let (yaw_rate_rad_s, tilt_rate_rad_s) = match (yaw_rate, tilt_rate) {
            (Some(y), Some(t)) => (y, t),
            (y, t) => {
                let (dy, dt) = derived.ok_or(Rejected::NoRateYet)?;
                (y.unwrap_or(dy), t.unwrap_or(dt))
            }
        };
        let mut state = GimbalState {
            yaw_rad: joints.yaw_rad,
            tilt_rad: joints.tilt_rad,
            roll_rad: joints.roll_rad,
            yaw_rate_rad_s,
            tilt_rate_rad_s,
            ..Default::default()
        };
        state.header.stamp_ns = stamp_ns;
        Ok(state)
    }

    /// The joint rates from the previous status to this one, if they make a rate.
    fn derive(&mut self, now: Joints) -> Option<(f64, f64)> {
        let Some(previous) = self.last else {
            self.last = Some(now);
            return None;
        };
        let dt = now.time_boot_ms.checked_sub(previous.time_boot_ms);
        // The same instant twice: the rate stands, from the same base.
        if dt != Some(0) {
            self.last = Some(now);
        }
        match dt {
            Some(0) => self.derived,
            Some(dt_ms) if dt_ms <= MAX_RATE_BASE_MS => {
                let dt_s = f64::from(dt_ms) * 1e-3;
                let rates = (
                    wrap_pi(now.yaw_rad - previous.yaw_rad) / dt_s,
                    (now.tilt_rad - previous.tilt_rad) / dt_s,
                );
                self.derived = Some(rates);
                Some(rates)
            }
            // A gap, or time ran back (a reboot): start again from this status.
            _ => {
                self.derived = None;
                None
            }
        }
    }
}

/// An earth-frame report (pitch and roll from the horizon, yaw from `delta_yaw` when the
/// vehicle-frame flag says so, else the quaternion's) as the camera's attitude in the base.
fn earth_to_base(
    q: UnitQuaternion<f64>,
    status: &GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
    ned_from_body: UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    let (roll, pitch, yaw_in_q) = q.euler_angles();
    let relative_yaw = if status.delta_yaw.is_finite()
        && status
            .flags
            .contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
    {
        f64::from(status.delta_yaw)
    } else {
        yaw_in_q
    };
    let heading = ned_from_body.euler_angles().2;
    let ned_from_mount = UnitQuaternion::from_euler_angles(roll, pitch, heading + relative_yaw);
    ned_from_body.inverse() * ned_from_mount
}

/// The vehicle's Euler roll and pitch rates from its body rates (p, q, r).
fn lean_rates(ned_from_body: &UnitQuaternion<f64>, body_rates: &Vector3<f64>) -> (f64, f64) {
    let (roll, pitch, _) = ned_from_body.euler_angles();
    let (p, q, r) = (body_rates.x, body_rates.y, body_rates.z);
    let roll_rate = p + (q * roll.sin() + r * roll.cos()) * pitch.tan();
    let pitch_rate = q * roll.cos() - r * roll.sin();
    (roll_rate, pitch_rate)
}

/// What the bridge knows of the platform when it turns joint rates into the mount's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountPose {
    pub ned_from_body: UnitQuaternion<f64>,
    pub body_rates_rad_s: Vector3<f64>,
    pub gimbal_yaw_rad: f64,
}

/// The joint rates `command` wants, as GIMBAL_MANAGER_SET_PITCHYAW for a mount of
/// `conventions` (angles NaN: rates only; yaw in the vehicle frame). `None` for a NaN
/// command, or when an earth-frame pitch rate is needed and the pose is not known.
///
/// An earth-frame mount (ArduPilot, `AP_Mount_Servo.cpp` `update_angle_outputs`) sets its
/// pitch servo to the earth-frame target less the vehicle's lean rotated to the mount's yaw,
/// `pitch cos(yaw) - roll sin(yaw)`; for the joint to turn at the wanted rate the target must
/// turn at that rate plus the lean's.
pub fn mount_rates(
    command: &GimbalRateCommand,
    conventions: MountConventions,
    pose: Option<&MountPose>,
    target: Target,
) -> Option<MavMessage> {
    let (yaw_rate, tilt_rate) = (command.yaw_rate_rad_s, command.tilt_rate_rad_s);
    if !(yaw_rate.is_finite() && tilt_rate.is_finite()) {
        return None;
    }
    let pitch_rate = match conventions.pitch_rate {
        PitchRateFrame::Joint => tilt_rate,
        PitchRateFrame::Earth => {
            let pose = pose?;
            let (roll, pitch, _) = pose.ned_from_body.euler_angles();
            let (roll_rate, pitch_rate) = lean_rates(&pose.ned_from_body, &pose.body_rates_rad_s);
            let (s, c) = pose.gimbal_yaw_rad.sin_cos();
            let lean_rate = pitch_rate * c - roll_rate * s - (pitch * s + roll * c) * yaw_rate;
            tilt_rate + lean_rate
        }
    };
    pitch_rate
        .is_finite()
        .then(|| rates_message(conventions.rate_message, pitch_rate, yaw_rate, target))
}

impl RateMessage {
    /// The message, for the link budget.
    pub fn kind(self) -> MessageKind {
        match self {
            RateMessage::PitchYaw => MessageKind::of::<GIMBAL_MANAGER_SET_PITCHYAW_DATA>(),
            RateMessage::SetAttitude => MessageKind::of::<GIMBAL_MANAGER_SET_ATTITUDE_DATA>(),
        }
    }
}

/// Rates only, in the message the mount's manager takes: `pitch_rate_rad_s` in the mount's
/// pitch-rate frame, `yaw_rate_rad_s` about the vehicle's z-axis.
pub fn rates_message(
    kind: RateMessage,
    pitch_rate_rad_s: f64,
    yaw_rate_rad_s: f64,
    target: Target,
) -> MavMessage {
    match kind {
        RateMessage::PitchYaw => pitchyaw_rates(pitch_rate_rad_s, yaw_rate_rad_s, target),
        // A NaN quaternion and roll rate: rates only, yaw in the vehicle frame
        // (`InputMavlinkGimbalV2::_process_set_attitude`, PX4 v1.15).
        RateMessage::SetAttitude => {
            MavMessage::GIMBAL_MANAGER_SET_ATTITUDE(GIMBAL_MANAGER_SET_ATTITUDE_DATA {
                flags: GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME,
                q: [f32::NAN; 4],
                angular_velocity_x: f32::NAN,
                angular_velocity_y: pitch_rate_rad_s as f32,
                angular_velocity_z: yaw_rate_rad_s as f32,
                target_system: target.system,
                target_component: target.component,
                gimbal_device_id: target.gimbal_device_id,
            })
        }
    }
}

/// GIMBAL_MANAGER_SET_PITCHYAW with rates only: angles NaN, yaw in the vehicle frame (no
/// YAW_LOCK, the only flag ArduPilot reads: `AP_Mount::handle_gimbal_manager_set_pitchyaw`).
fn pitchyaw_rates(pitch_rate_rad_s: f64, yaw_rate_rad_s: f64, target: Target) -> MavMessage {
    MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(GIMBAL_MANAGER_SET_PITCHYAW_DATA {
        flags: GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME,
        pitch: f32::NAN,
        yaw: f32::NAN,
        pitch_rate: pitch_rate_rad_s as f32,
        yaw_rate: yaw_rate_rad_s as f32,
        target_system: target.system,
        target_component: target.component,
        gimbal_device_id: target.gimbal_device_id,
    })
}

#[cfg(test)]
mod tests;
