//! MAVLink to trackdrop and back, pure. Conventions are ArduPilot's on the MAVLink side; this
//! is the one place that converts gimbal pitch from the horizon to tilt from nadir.

use mavlink::dialects::ardupilotmega::{
    CameraTrackingStatusFlags, GimbalDeviceFlags, GimbalManagerFlags, MavCmd, MavFrame, MavMessage,
    PositionTargetTypemask, ATTITUDE_DATA, CAMERA_TRACKING_GEO_STATUS_DATA, COMMAND_LONG_DATA,
    GIMBAL_DEVICE_ATTITUDE_STATUS_DATA, GIMBAL_MANAGER_SET_PITCHYAW_DATA, GLOBAL_POSITION_INT_DATA,
    LOCAL_POSITION_NED_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_messages::{
    AltitudeSource, GimbalRateCommand, GimbalState, GuidanceSetpoint, SetpointKind, TrackStatus,
    Tracks, UavState,
};

/// Where the gimbal's reported attitude is referenced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GimbalAttitude {
    /// An unstabilised yaw-pitch gimbal reports its joints relative to the body (the
    /// simulator, servo gimbals without stabilisation).
    #[default]
    Joints,
    /// A stabilised gimbal reports pitch from the horizon (earth frame) and yaw relative to the
    /// vehicle, as Gimbal Protocol v2 says; the joints follow from the vehicle's attitude.
    Earth,
}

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

/// Who we talk to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    pub system: u8,
    pub component: u8,
    pub gimbal_device_id: u8,
}

/// Gimbal pitch from the horizon (MAVLink, negative down) to tilt from nadir (trackdrop).
pub fn tilt_from_pitch(pitch_rad: f64) -> f64 {
    pitch_rad + std::f64::consts::FRAC_PI_2
}

fn quaternion(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [w, x, y, z] = q.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    (q.norm() > 0.5 && q.coords.iter().all(|c| c.is_finite()))
        .then(|| UnitQuaternion::from_quaternion(q))
}

/// Why a message could not become state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Rejected {
    #[error("non-finite values")]
    NotFinite,
    #[error("no position yet to go with the attitude")]
    NoPosition,
    #[error("no attitude yet to refer an earth-frame gimbal to")]
    NoAttitude,
}

/// Collects the state messages and emits a `UavState` per ATTITUDE, with the latest position
/// carried to the attitude's time along its velocity.
#[derive(Default)]
pub struct StateAssembler {
    local: Option<(u64, LOCAL_POSITION_NED_DATA)>,
    global: Option<GLOBAL_POSITION_INT_DATA>,
    attitude: Option<UnitQuaternion<f64>>,
    /// How old a position may be when it is carried to an attitude.
    pub max_position_age_ns: u64,
}

impl StateAssembler {
    pub fn new(max_position_age_ns: u64) -> Self {
        Self {
            max_position_age_ns,
            ..Default::default()
        }
    }

    pub fn local_position(
        &mut self,
        stamp_ns: u64,
        p: &LOCAL_POSITION_NED_DATA,
    ) -> Result<(), Rejected> {
        let finite = [p.x, p.y, p.z, p.vx, p.vy, p.vz]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(Rejected::NotFinite);
        }
        self.local = Some((stamp_ns, p.clone()));
        Ok(())
    }

    pub fn global_position(&mut self, p: &GLOBAL_POSITION_INT_DATA) {
        self.global = Some(p.clone());
    }

    pub fn attitude(&mut self, stamp_ns: u64, a: &ATTITUDE_DATA) -> Result<UavState, Rejected> {
        let values = [
            a.roll,
            a.pitch,
            a.yaw,
            a.rollspeed,
            a.pitchspeed,
            a.yawspeed,
        ];
        if !values.iter().all(|v| v.is_finite()) {
            return Err(Rejected::NotFinite);
        }
        let q = UnitQuaternion::from_euler_angles(
            f64::from(a.roll),
            f64::from(a.pitch),
            f64::from(a.yaw),
        );
        self.attitude = Some(q);
        let Some((position_ns, p)) = &self.local else {
            return Err(Rejected::NoPosition);
        };
        if stamp_ns.abs_diff(*position_ns) > self.max_position_age_ns {
            return Err(Rejected::NoPosition);
        }
        let dt = (stamp_ns as f64 - *position_ns as f64) * 1e-9;
        let v = Vector3::new(p.vx, p.vy, p.vz).cast::<f64>();
        let position = Vector3::new(p.x, p.y, p.z).cast::<f64>() + v * dt;
        let mut state = UavState {
            position_ned_m: position.into(),
            velocity_ned_m_s: v.into(),
            ned_from_body_wxyz: [q.w, q.i, q.j, q.k],
            body_rates_rad_s: [a.rollspeed, a.pitchspeed, a.yawspeed].map(f64::from),
            height_above_ground_m: -position.z,
            altitude_source: AltitudeSource::Fused,
            ..Default::default()
        };
        state.header.stamp_ns = stamp_ns;
        if let Some(g) = &self.global {
            state.latitude_deg = f64::from(g.lat) * 1e-7;
            state.longitude_deg = f64::from(g.lon) * 1e-7;
            state.altitude_amsl_m = f64::from(g.alt) * 1e-3;
            state.height_above_ground_m = f64::from(g.relative_alt) * 1e-3 - v.z * dt;
        }
        Ok(state)
    }

    /// The gimbal's joints from its status, under `frame`.
    pub fn gimbal(
        &self,
        stamp_ns: u64,
        g: &GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
        frame: GimbalAttitude,
    ) -> Result<GimbalState, Rejected> {
        let q = quaternion(g.q).ok_or(Rejected::NotFinite)?;
        let (_, pitch, yaw_from_q) = q.euler_angles();
        // Gimbal Protocol v2 puts the yaw relative to the vehicle in delta_yaw (NaN if unknown).
        let yaw = if g.delta_yaw.is_finite()
            && g.flags
                .contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
        {
            f64::from(g.delta_yaw)
        } else {
            yaw_from_q
        };
        let yaw_rate = if g.delta_yaw_velocity.is_finite() {
            f64::from(g.delta_yaw_velocity)
        } else {
            f64::from(g.angular_velocity_z)
        };
        let tilt_rate = f64::from(g.angular_velocity_y);
        if !(yaw_rate.is_finite() && tilt_rate.is_finite()) {
            return Err(Rejected::NotFinite);
        }
        let (yaw_rad, tilt_rad) = match frame {
            GimbalAttitude::Joints => (yaw, tilt_from_pitch(pitch)),
            GimbalAttitude::Earth => {
                let body = self.attitude.ok_or(Rejected::NoAttitude)?;
                let heading = body.euler_angles().2;
                // The optical axis in NED: pitch from the horizon, yaw = heading + relative yaw.
                let (sp, cp) = pitch.sin_cos();
                let (sy, cy) = (heading + yaw).sin_cos();
                let axis = body.inverse() * Vector3::new(cp * cy, cp * sy, -sp);
                (axis.y.atan2(axis.x), axis.xy().norm().atan2(axis.z))
            }
        };
        let mut state = GimbalState {
            yaw_rad,
            tilt_rad,
            yaw_rate_rad_s: yaw_rate,
            tilt_rate_rad_s: tilt_rate,
            ..Default::default()
        };
        state.header.stamp_ns = stamp_ns;
        Ok(state)
    }
}

/// Joint rates as Gimbal Protocol v2 rates (angles NaN: leave them to the rates).
pub fn gimbal_rates(command: &GimbalRateCommand, target: Target) -> Option<MavMessage> {
    let finite = command.yaw_rate_rad_s.is_finite() && command.tilt_rate_rad_s.is_finite();
    finite.then_some(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(
        GIMBAL_MANAGER_SET_PITCHYAW_DATA {
            flags: GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME,
            pitch: f32::NAN,
            yaw: f32::NAN,
            pitch_rate: command.tilt_rate_rad_s as f32,
            yaw_rate: command.yaw_rate_rad_s as f32,
            target_system: target.system,
            target_component: target.component,
            gimbal_device_id: target.gimbal_device_id,
        },
    ))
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
        lat: (at.latitude_deg * 1e7).round() as i32,
        lon: (at.longitude_deg * 1e7).round() as i32,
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

/// ArduCopter's GUIDED mode (custom mode 4, with the custom-mode flag).
pub fn set_guided() -> (MavCmd, [f32; 7]) {
    (
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

#[cfg(test)]
mod tests;
