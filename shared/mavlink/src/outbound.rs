//! What the bridge sends: guidance setpoints, commands (the release, the mode, the gimbal
//! manager's control) and the primary track for the GCS, as the autopilot expects them.

use mavlink::dialects::ardupilotmega::{
    CameraTrackingStatusFlags, MavAutopilot, MavCmd, MavFrame, MavMessage, MavModeFlag, MavState,
    MavType, PositionTargetTypemask, CAMERA_TRACKING_GEO_STATUS_DATA, COMMAND_LONG_DATA,
    HEARTBEAT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA, TIMESYNC_DATA,
};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_messages::{GuidanceSetpoint, SetpointKind, TrackStatus, Tracks, UavState};

use crate::units::deg_e7_from_deg;
use crate::Target;

/// How the payload is let go.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReleaseMethod {
    /// MAV_CMD_DO_GRIPPER, GRIPPER_ACTION_RELEASE.
    Gripper { instance: u8 },
    /// MAV_CMD_DO_SET_SERVO on a channel, to a pulse width.
    Servo { channel: u8, pwm_us: u16 },
}

impl Default for ReleaseMethod {
    fn default() -> Self {
        ReleaseMethod::Gripper { instance: 1 }
    }
}

/// The primary track for the ground control station, as CAMERA_TRACKING_GEO_STATUS. Tracks are
/// in the autopilot's local NED frame, as the UAV's position is; the target's WGS84 position is
/// the UAV's plus the offset between them (a tangent plane at the UAV, exact to millimetres
/// over the few hundred metres a camera sees). Without a primary track the status is IDLE.
pub fn geo_status(tracks: &Tracks, uav: &UavState) -> MavMessage {
    let idle = CAMERA_TRACKING_GEO_STATUS_DATA {
        lat: 0,
        lon: 0,
        alt: f32::NAN,
        h_acc: f32::NAN,
        v_acc: f32::NAN,
        vel_n: f32::NAN,
        vel_e: f32::NAN,
        vel_d: f32::NAN,
        vel_acc: f32::NAN,
        dist: f32::NAN,
        hdg: f32::NAN,
        hdg_acc: f32::NAN,
        tracking_status: CameraTrackingStatusFlags::CAMERA_TRACKING_STATUS_FLAGS_IDLE,
        camera_device_id: 0,
    };
    let located = uav.latitude_deg != 0.0 || uav.longitude_deg != 0.0;
    let Some(track) = tracks
        .primary()
        .filter(|t| t.status != TrackStatus::Tentative && located)
    else {
        return MavMessage::CAMERA_TRACKING_GEO_STATUS(idle);
    };
    let offset = Vector3::from(track.position_ned_m) - Vector3::from(uav.position_ned_m);
    let here = Home(Wgs84 {
        latitude_deg: uav.latitude_deg,
        longitude_deg: uav.longitude_deg,
        altitude_m: uav.altitude_amsl_m,
    });
    let at = here.to_wgs84(&offset);
    let [v_n, v_e, v_d] = track.velocity_ned_m_s;
    let (p, v) = (&track.position_cov_m2, &track.velocity_cov_m2_s2);
    let mut flags = CameraTrackingStatusFlags::CAMERA_TRACKING_STATUS_FLAGS_ACTIVE;
    if track.status == TrackStatus::Coasting {
        flags |= CameraTrackingStatusFlags::CAMERA_TRACKING_STATUS_FLAGS_COASTING;
    }
    MavMessage::CAMERA_TRACKING_GEO_STATUS(CAMERA_TRACKING_GEO_STATUS_DATA {
        lat: deg_e7_from_deg(at.latitude_deg).unwrap_or(0),
        lon: deg_e7_from_deg(at.longitude_deg).unwrap_or(0),
        alt: at.altitude_m as f32,
        h_acc: p[0].max(p[4]).sqrt() as f32,
        v_acc: p[8].sqrt() as f32,
        vel_n: v_n as f32,
        vel_e: v_e as f32,
        vel_d: v_d as f32,
        vel_acc: v[0].max(v[4]).sqrt() as f32,
        dist: offset.norm() as f32,
        hdg: v_e.atan2(v_n) as f32,
        hdg_acc: f32::NAN,
        tracking_status: flags,
        ..idle
    })
}

/// A guidance setpoint as SET_POSITION_TARGET_LOCAL_NED.
pub fn guidance(setpoint: &GuidanceSetpoint, target: Target) -> Option<MavMessage> {
    use PositionTargetTypemask as M;
    let p = setpoint.position_ned_m;
    let v = setpoint.velocity_ned_m_s;
    let ignore_accel = M::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    let mut mask = ignore_accel;
    if setpoint.kind == SetpointKind::Velocity {
        mask |= M::POSITION_TARGET_TYPEMASK_X_IGNORE
            | M::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M::POSITION_TARGET_TYPEMASK_Z_IGNORE;
    } else if !p.iter().all(|x| x.is_finite()) {
        return None;
    }
    if !v.iter().all(|x| x.is_finite()) {
        return None;
    }
    if !setpoint.yaw_rad.is_finite() {
        mask |= M::POSITION_TARGET_TYPEMASK_YAW_IGNORE;
    }
    Some(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            // ArduPilot ignores the sender's boot time here.
            time_boot_ms: 0,
            x: p[0] as f32,
            y: p[1] as f32,
            z: p[2] as f32,
            vx: v[0] as f32,
            vy: v[1] as f32,
            vz: v[2] as f32,
            yaw: if setpoint.yaw_rad.is_finite() {
                setpoint.yaw_rad as f32
            } else {
                0.0
            },
            type_mask: mask,
            target_system: target.system,
            target_component: target.component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        },
    ))
}

/// A companion computer's heartbeat (the bridge's, the simulated world's): an autopilot keeps a
/// link's streams going while it hears one, and a GCS on the same network can tell it from the
/// autopilot by its type.
pub fn companion_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A COMMAND_LONG to the autopilot.
pub fn command(command: MavCmd, params: [f32; 7], target: Target, confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command,
        target_system: target.system,
        target_component: target.component,
        confirmation,
    })
}

/// The command that opens the hook.
pub fn release(method: ReleaseMethod) -> (MavCmd, [f32; 7]) {
    match method {
        // param2 0 = GRIPPER_ACTION_RELEASE.
        ReleaseMethod::Gripper { instance } => (
            MavCmd::MAV_CMD_DO_GRIPPER,
            [f32::from(instance), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        ReleaseMethod::Servo { channel, pwm_us } => (
            MavCmd::MAV_CMD_DO_SET_SERVO,
            [
                f32::from(channel),
                f32::from(pwm_us),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
        ),
    }
}

#[cfg(test)]
mod tests;

/// TIMESYNC: `tc1` 0 asks the autopilot for its time, our `now_ns` in `ts1` to come back;
/// an answer to the autopilot's own request carries our time in `tc1` and its `ts1` echoed
/// (`GCS_MAVLINK::handle_timesync` in `libraries/GCS_MAVLink/GCS_Common.cpp` reads both).
pub fn timesync(tc1: i64, ts1: i64, target: Target) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1,
        ts1,
        target_system: target.system,
        target_component: target.component,
    })
}
