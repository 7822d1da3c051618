//! The messages the face builds from the world (the vehicle's status, the gimbal's attitude,
//! the heartbeat, STATUSTEXT, command results) and the setpoints it reads.

use mavlink::dialects::ardupilotmega::{
    GimbalDeviceErrorFlags, GimbalDeviceFlags, GpsFixType, MavAutopilot, MavFrame, MavLandedState,
    MavMessage, MavModeFlag, MavResult, MavSeverity, MavState, MavType, MavVtolState,
    PositionTargetTypemask, BATTERY_STATUS_DATA, EXTENDED_SYS_STATE_DATA,
    GIMBAL_DEVICE_ATTITUDE_STATUS_DATA, GPS_GLOBAL_ORIGIN_DATA, GPS_RAW_INT_DATA, HEARTBEAT_DATA,
    HOME_POSITION_DATA, STATUSTEXT_DATA, SYS_STATUS_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};
use trackdrop_geometry::geodesy::Wgs84;

use trackdrop_mavlink::units::{deg_e7_from_deg, mm_from_m, pitch_from_tilt};
use trackdrop_sim::autopilot::{Autopilot, FlightMode, Refusal};
use trackdrop_sim::battery::{self};
use trackdrop_sim::mount::MountKind;
use trackdrop_sim::vehicle::Setpoint;
use trackdrop_sim::world::{GimbalReading, World};

/// MAV_COMP_ID_AUTOPILOT1: ArduPilot sends everything, its gimbal's status included, from here.
use super::{custom_mode, MavlinkFace, Outgoing, GIMBAL_DEVICE_ID};

impl MavlinkFace {
    /// One of the vehicle's status messages, as ArduCopter fills it
    /// (`GCS_MAVLINK::send_sys_status`, `send_battery_status`, `AP_GPS::send_mavlink_gps_raw`,
    /// `GCS_MAVLINK_Copter::landed_state`); the battery drains up to now first.
    pub(super) fn vehicle_status(
        &mut self,
        id: u32,
        autopilot: &Autopilot,
        world: &World,
    ) -> MavMessage {
        let now = world.time_s();
        let airborne = Autopilot::airborne(world);
        let current_a = battery::current_a(autopilot.armed(), airborne);
        self.battery.drain(current_a, now - self.battery_at_s);
        self.battery_at_s = now;
        let voltage_mv = (self.battery.voltage_v(current_a) * 1e3).round() as u16;
        let current_ca = (current_a * 100.0).round() as i16;
        let remaining = (self.battery.charge() * 100.0).round() as i8;
        let home = |h: Wgs84| {
            let (latitude, longitude) = (
                deg_e7_from_deg(h.latitude_deg).unwrap_or_default(),
                deg_e7_from_deg(h.longitude_deg).unwrap_or_default(),
            );
            (latitude, longitude, mm_from_m(h.altitude_m))
        };
        match id {
            1 => MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                voltage_battery: voltage_mv,
                current_battery: current_ca,
                battery_remaining: remaining,
                ..Default::default()
            }),
            24 => {
                let vehicle = world.vehicle();
                let (lat, lon, alt) = home(self.home.to_wgs84(&vehicle.position_ned_m));
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: (now * 1e6) as u64,
                    fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                    lat,
                    lon,
                    alt,
                    eph: 80,
                    epv: 120,
                    satellites_visible: 14,
                    ..Default::default()
                })
            }
            147 => {
                let mut voltages = [u16::MAX; 10];
                voltages[0] = voltage_mv;
                MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                    id: 0,
                    voltages,
                    current_battery: current_ca,
                    current_consumed: self.battery.consumed_mah().round() as i32,
                    battery_remaining: remaining,
                    ..Default::default()
                })
            }
            49 => {
                let (latitude, longitude, altitude) = home(self.home.0);
                MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude,
                    longitude,
                    altitude,
                    ..Default::default()
                })
            }
            242 => {
                let (latitude, longitude, altitude) = home(self.home.0);
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude,
                    longitude,
                    altitude,
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                })
            }
            _ => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state: match (autopilot.armed() && airborne, autopilot.mode()) {
                    (false, _) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    (true, FlightMode::Land) => MavLandedState::MAV_LANDED_STATE_LANDING,
                    (true, _) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                },
            }),
        }
    }
}

/// The gimbal's status as the mount reports it. The rate servo: its joints, with their rates.
/// ArduPilot's servo mount (`AP_Mount_Backend::send_gimbal_device_attitude_status`): the
/// body-frame servo angles, roll included, beside flags 44, every rate and `delta_yaw` NaN.
/// (ArduPilot reports the angles it demands of its servos; these are the servos' own.)
pub(super) fn gimbal_status(
    reading: &GimbalReading,
    mount: MountKind,
) -> GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
    let j = reading.joints;
    let q =
        UnitQuaternion::from_euler_angles(reading.roll_rad, pitch_from_tilt(j.tilt_rad), j.yaw_rad);
    let status = GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
        time_boot_ms: (reading.measured_at_s * 1e3) as u32,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        angular_velocity_x: 0.0,
        angular_velocity_y: reading.rates.tilt_rad_s as f32,
        angular_velocity_z: reading.rates.yaw_rad_s as f32,
        failure_flags: GimbalDeviceErrorFlags::empty(),
        flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
        target_system: 0,
        target_component: 0,
        delta_yaw: j.yaw_rad as f32,
        delta_yaw_velocity: reading.rates.yaw_rad_s as f32,
        gimbal_device_id: GIMBAL_DEVICE_ID,
    };
    match mount {
        MountKind::RateServo => status,
        MountKind::ArdupilotServo => GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
            angular_velocity_x: f32::NAN,
            angular_velocity_y: f32::NAN,
            angular_velocity_z: f32::NAN,
            flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_ROLL_LOCK
                | GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                | GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
            delta_yaw: f32::NAN,
            delta_yaw_velocity: f32::NAN,
            ..status
        },
    }
}

pub(super) fn refusal(result: Result<(), Refusal>) -> MavResult {
    match result {
        Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
        Err(Refusal::OutOfRange) => MavResult::MAV_RESULT_DENIED,
        Err(_) => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
    }
}

pub(super) fn status(severity: MavSeverity, text: &str) -> Outgoing {
    Outgoing::now(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text.into(),
        ..Default::default()
    }))
}

pub(super) fn heartbeat(autopilot: &Autopilot) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if autopilot.armed() {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    if matches!(autopilot.mode(), FlightMode::Guided | FlightMode::Auto) {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: custom_mode(autopilot.mode()),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode,
        system_status: if autopilot.armed() {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// The type-mask bits that ignore the position, and the velocity.
pub const POSITION_BITS: PositionTargetTypemask =
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        .union(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE)
        .union(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE);
pub const VELOCITY_BITS: PositionTargetTypemask =
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        .union(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE)
        .union(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE);

/// A SET_POSITION_TARGET in a local frame as a setpoint: position if the mask keeps it, else
/// velocity; `None` for frames or masks ArduPilot would not act on either.
#[allow(deprecated)] // MAV_FRAME_BODY_NED is superseded but still what GCSs send.
pub(super) fn local_setpoint(
    frame: MavFrame,
    mask: PositionTargetTypemask,
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    yaw: f64,
    world: &World,
) -> Option<Setpoint> {
    use PositionTargetTypemask as M;
    let vehicle = world.vehicle();
    let yaw_rad =
        (!mask.contains(M::POSITION_TARGET_TYPEMASK_YAW_IGNORE) && yaw.is_finite()).then_some(yaw);
    let heading = UnitQuaternion::from_euler_angles(0.0, 0.0, vehicle.yaw_rad);
    let (position, velocity) = match frame {
        MavFrame::MAV_FRAME_LOCAL_NED => (position, velocity),
        MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (vehicle.position_ned_m + position, velocity),
        MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => (
            vehicle.position_ned_m + heading * position,
            heading * velocity,
        ),
        _ => return None,
    };
    let keeps = |bits: M| !mask.intersects(bits);
    let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    if keeps(POSITION_BITS) && finite(&position) {
        Some(Setpoint::Position {
            position_ned_m: position,
            yaw_rad,
        })
    } else if keeps(VELOCITY_BITS) && finite(&velocity) {
        Some(Setpoint::Velocity {
            velocity_ned_m_s: velocity,
            yaw_rad,
        })
    } else {
        None
    }
}
