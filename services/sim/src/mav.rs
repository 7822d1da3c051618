//! The simulator's MAVLink face: what an ArduCopter SITL with a servo gimbal and a gripper says
//! and how it answers, over the simulated world. Pure (messages in, messages out); the sockets
//! are in `link`.
//!
//! Conventions are ArduPilot's: gimbal pitch from the horizon (negative down), in radians in
//! GIMBAL_MANAGER_SET_PITCHYAW and in degrees in MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, NaN meaning
//! "leave as is"; the gimbal reports GIMBAL_DEVICE_ATTITUDE_STATUS with its yaw in the vehicle
//! frame. This gimbal is not stabilised, so the quaternion it reports is its joint angles
//! relative to the body (roll 0, pitch = tilt - 90 deg, yaw = joint yaw).

use std::collections::BTreeMap;

use mavlink::dialects::ardupilotmega::{
    GimbalManagerFlags, MavCmd, MavFrame, MavMessage, MavResult, MavSeverity, ATTITUDE_DATA,
    COMMAND_ACK_DATA, GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA, TIMESYNC_DATA,
};
use mavlink::{MavHeader, Message};
use nalgebra::Vector3;
use trackdrop_control::Rates;
use trackdrop_geometry::frames::wrap_pi;
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_geometry::GimbalJoints;
use trackdrop_mavlink::payload::{GRIPPER_RELEASED_TEXT, GRIPPER_RELEASING_TEXT};

use crate::follow::gripper::{GRIP_RELEASE_PWM, SITL_GRIPPER_SERVO};
use trackdrop_mavlink::profile::Autopilot as Profile;
use trackdrop_mavlink::units::{
    cm_s_from_m_s, deg_e7_from_deg, deg_from_deg_e7, mm_from_m, tilt_from_pitch,
};
use trackdrop_sim::autopilot::{Autopilot, FlightMode, GimbalTarget};
use trackdrop_sim::battery::Battery;
use trackdrop_sim::mount::MountKind;
use trackdrop_sim::payload::Payload;
use trackdrop_sim::scenario::AutopilotSpec;
use trackdrop_sim::vehicle::Setpoint;
use trackdrop_sim::world::World;

/// MAV_COMP_ID_AUTOPILOT1: ArduPilot sends everything, its gimbal's status included, from here.
use messages::{gimbal_status, heartbeat, local_setpoint, refusal, status};
pub use messages::{POSITION_BITS, VELOCITY_BITS};

pub const AUTOPILOT_COMPONENT: u8 = 1;
/// The mount instance ArduPilot names in GIMBAL_DEVICE_ATTITUDE_STATUS.
pub const GIMBAL_DEVICE_ID: u8 = 1;

const HEARTBEAT_ID: u32 = 0;
/// What can be streamed: the state messages a GCS and the bridge ask for, at the default rate
/// until asked otherwise.
const STREAMED: [u32; 4] = [30, 32, 33, 285];
/// The vehicle's status (SYS_STATUS, GPS_RAW_INT, BATTERY_STATUS, GPS_GLOBAL_ORIGIN,
/// HOME_POSITION, EXTENDED_SYS_STATE), the physics' truth (SIM_STATE) and the servo outputs
/// (SERVO_OUTPUT_RAW): sent only once asked for, as ArduCopter, whose stream groups all
/// default to 0 Hz on a companion's port and which streams SIM_STATE in none. SIM_STATE last,
/// after the undelayed SERVO_OUTPUT_RAW of its instant, as in the recorded ArduCopter's bursts.
const ON_REQUEST: [u32; 8] = [1, 24, 147, 49, 242, 245, 36, 108];

/// A message to send, from the autopilot component, `delay_s` from now (sensor latency).
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub delay_s: f64,
    pub message: MavMessage,
}

impl Outgoing {
    fn now(message: MavMessage) -> Self {
        Self {
            delay_s: 0.0,
            message,
        }
    }
}

/// The simulator is an ArduCopter: its modes are ArduCopter's, by name.
const COPTER: Profile = Profile::ArduCopter;

fn mode_name(mode: FlightMode) -> &'static str {
    match mode {
        FlightMode::Stabilize => "STABILIZE",
        FlightMode::Auto => "AUTO",
        FlightMode::Guided => "GUIDED",
        FlightMode::Loiter => "LOITER",
        FlightMode::Land => "LAND",
    }
}

/// ArduCopter's custom_mode number for `mode`.
pub fn custom_mode(mode: FlightMode) -> u32 {
    // Every name above is one of ArduCopter's (tested).
    COPTER.mode_number(mode_name(mode)).unwrap_or_default()
}

fn mode_from_custom(custom: u32) -> Option<FlightMode> {
    [
        FlightMode::Stabilize,
        FlightMode::Auto,
        FlightMode::Guided,
        FlightMode::Loiter,
        FlightMode::Land,
    ]
    .into_iter()
    .find(|m| Some(mode_name(*m)) == COPTER.mode_name(custom))
}

pub struct MavlinkFace {
    home: Home,
    /// Message id to period; absent means the default rate, `None` means off.
    intervals: BTreeMap<u32, Option<f64>>,
    next_due_s: BTreeMap<u32, f64>,
    default_period_s: f64,
    /// Gimbal targets stay as they are for a field given as NaN.
    gimbal_joints: GimbalJoints,
    mount: MountKind,
    battery: Battery,
    /// World time the battery was last drained to.
    battery_at_s: f64,
    /// "Gripper load released" was said.
    released_said: bool,
    pub counters: FaceCounters,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaceCounters {
    pub commands: u64,
    pub refused: u64,
    pub ignored: u64,
}

impl MavlinkFace {
    pub fn new(spec: &AutopilotSpec) -> Self {
        Self {
            home: Home(spec.home),
            intervals: BTreeMap::new(),
            next_due_s: BTreeMap::new(),
            default_period_s: 1.0 / spec.default_rate_hz,
            gimbal_joints: GimbalJoints::default(),
            mount: spec.mount,
            battery: Battery::default(),
            battery_at_s: 0.0,
            released_said: false,
            counters: FaceCounters::default(),
        }
    }

    fn period_s(&self, id: u32) -> Option<f64> {
        if id == HEARTBEAT_ID {
            return Some(1.0);
        }
        if ON_REQUEST.contains(&id) {
            return self.intervals.get(&id).copied().flatten();
        }
        self.intervals
            .get(&id)
            .copied()
            .unwrap_or(Some(self.default_period_s))
    }

    /// Answers one message from a GCS or companion.
    #[allow(deprecated)] // SET_MODE is superseded, but pymavlink and GCSs still send it.
    pub fn handle(
        &mut self,
        from: MavHeader,
        message: &MavMessage,
        autopilot: &mut Autopilot,
        world: &mut World,
        system_id: u8,
    ) -> Vec<Outgoing> {
        if message
            .target_system_id()
            .is_some_and(|s| s != 0 && s != system_id)
        {
            return Vec::new();
        }
        match message {
            MavMessage::COMMAND_LONG(c) => {
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(from, c.command, params, autopilot, world)
            }
            MavMessage::COMMAND_INT(c) => {
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(from, c.command, params, autopilot, world)
            }
            MavMessage::SET_MODE(m) => match mode_from_custom(m.custom_mode) {
                Some(mode) => {
                    autopilot.set_mode(mode, world);
                    vec![status(
                        MavSeverity::MAV_SEVERITY_INFO,
                        &format!("Mode {mode:?}"),
                    )]
                }
                None => {
                    self.counters.refused += 1;
                    vec![status(MavSeverity::MAV_SEVERITY_WARNING, "Unknown mode")]
                }
            },
            // ArduPilot answers a request with its time since boot in nanoseconds and the
            // request's ts1 (`GCS_MAVLINK::handle_timesync`, `GCS_Common.cpp`).
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                vec![Outgoing::now(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (world.time_s() * 1e9) as i64,
                    ts1: t.ts1,
                    ..Default::default()
                }))]
            }
            MavMessage::PARAM_REQUEST_READ(r) => sitl::param_value(r, world)
                .map(Outgoing::now)
                .into_iter()
                .collect(),
            MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(g) => {
                self.point_gimbal(
                    [g.pitch, g.yaw, g.pitch_rate, g.yaw_rate].map(f64::from),
                    g.flags,
                    autopilot,
                    world,
                );
                Vec::new()
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                let position = Vector3::new(t.x, t.y, t.z).cast::<f64>();
                let velocity = Vector3::new(t.vx, t.vy, t.vz).cast::<f64>();
                let setpoint = local_setpoint(
                    t.coordinate_frame,
                    t.type_mask,
                    position,
                    velocity,
                    f64::from(t.yaw),
                    world,
                );
                self.guide(setpoint, autopilot, world)
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(t) => {
                let setpoint = self.global_setpoint(t, world);
                self.guide(setpoint, autopilot, world)
            }
            _ => Vec::new(),
        }
    }

    fn guide(
        &mut self,
        setpoint: Option<Setpoint>,
        autopilot: &mut Autopilot,
        world: &World,
    ) -> Vec<Outgoing> {
        // ArduPilot acknowledges no setpoint; one it cannot use is dropped, as here.
        match setpoint.map(|s| autopilot.guide(s, world)) {
            Some(Ok(())) => {}
            _ => self.counters.ignored += 1,
        }
        Vec::new()
    }

    #[allow(deprecated)] // The *_INT frames are what ArduPilot and pymavlink still send.
    fn global_setpoint(
        &self,
        t: &mavlink::dialects::ardupilotmega::SET_POSITION_TARGET_GLOBAL_INT_DATA,
        world: &World,
    ) -> Option<Setpoint> {
        let home = self.home.0;
        let altitude_m = match t.coordinate_frame {
            MavFrame::MAV_FRAME_GLOBAL_INT | MavFrame::MAV_FRAME_GLOBAL => f64::from(t.alt),
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT => home.altitude_m + f64::from(t.alt),
            _ => return None,
        };
        let point = self.home.to_ned(&Wgs84 {
            latitude_deg: deg_from_deg_e7(t.lat_int),
            longitude_deg: deg_from_deg_e7(t.lon_int),
            altitude_m,
        });
        let velocity = Vector3::new(t.vx, t.vy, t.vz).cast::<f64>();
        local_setpoint(
            MavFrame::MAV_FRAME_LOCAL_NED,
            t.type_mask,
            point,
            velocity,
            f64::from(t.yaw),
            world,
        )
    }

    fn point_gimbal(
        &mut self,
        [pitch, yaw, pitch_rate, yaw_rate]: [f64; 4],
        flags: GimbalManagerFlags,
        autopilot: &mut Autopilot,
        world: &World,
    ) {
        let truth = world.truth();
        // Yaw is in the vehicle frame unless the command says earth frame (or yaw lock).
        let earth = flags.intersects(
            GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_LOCK
                | GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME,
        );
        if pitch.is_finite() || yaw.is_finite() {
            if pitch.is_finite() {
                self.gimbal_joints.tilt_rad = tilt_from_pitch(pitch);
            }
            if yaw.is_finite() {
                self.gimbal_joints.yaw_rad = if earth {
                    wrap_pi(yaw - truth.vehicle.yaw_rad)
                } else {
                    yaw
                };
            }
            autopilot.point_gimbal(GimbalTarget::Angles(self.gimbal_joints));
        } else if pitch_rate.is_finite() || yaw_rate.is_finite() {
            self.gimbal_joints = truth.gimbal.angles;
            autopilot.point_gimbal(GimbalTarget::Rates(Rates {
                yaw_rad_s: if yaw_rate.is_finite() { yaw_rate } else { 0.0 },
                tilt_rad_s: if pitch_rate.is_finite() {
                    pitch_rate
                } else {
                    0.0
                },
            }));
        }
    }

    fn command(
        &mut self,
        from: MavHeader,
        command: MavCmd,
        p: [f32; 7],
        autopilot: &mut Autopilot,
        world: &mut World,
    ) -> Vec<Outgoing> {
        self.counters.commands += 1;
        let mut extra = Vec::new();
        let result = match command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                if STREAMED.contains(&id) || ON_REQUEST.contains(&id) {
                    let period = match p[1] {
                        i if i < 0.0 => None,
                        0.0 => Some(self.default_period_s),
                        i => Some(f64::from(i) * 1e-6),
                    };
                    self.intervals.insert(id, period);
                    self.next_due_s.remove(&id);
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0] as u32;
                match self.message(id, autopilot, world) {
                    Some(out) => {
                        extra.push(out);
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    None => MavResult::MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                autopilot.arm(p[0] >= 0.5);
                extra.push(status(
                    MavSeverity::MAV_SEVERITY_INFO,
                    if p[0] >= 0.5 {
                        "Arming motors"
                    } else {
                        "Disarming motors"
                    },
                ));
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MODE => match mode_from_custom(p[1] as u32) {
                Some(mode) => {
                    autopilot.set_mode(mode, world);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                None => MavResult::MAV_RESULT_DENIED,
            },
            MavCmd::MAV_CMD_NAV_TAKEOFF => refusal(autopilot.takeoff(f64::from(p[6]), world)),
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW => {
                self.point_gimbal(
                    [p[0], p[1], p[2], p[3]].map(|d| f64::from(d).to_radians()),
                    GimbalManagerFlags::from_bits_truncate(p[4] as u32),
                    autopilot,
                    world,
                );
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_GRIPPER if p[1] == 0.0 => self.release(autopilot, world, &mut extra),
            // Grabbing again in flight does not bring the payload back.
            MavCmd::MAV_CMD_DO_GRIPPER => MavResult::MAV_RESULT_ACCEPTED,
            MavCmd::MAV_CMD_DO_SET_SERVO
                if p[0] as u8 == SITL_GRIPPER_SERVO
                    && (p[1] - f32::from(GRIP_RELEASE_PWM)).abs() < 100.0 =>
            {
                self.release(autopilot, world, &mut extra)
            }
            MavCmd::MAV_CMD_DO_SET_SERVO => MavResult::MAV_RESULT_ACCEPTED,
            // ArduPilot records the primary controller and enforces nothing
            // (`AP_Mount_Backend::handle_command_do_gimbal_manager_configure`).
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE if (-3.0..=255.0).contains(&p[0]) => {
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE => MavResult::MAV_RESULT_FAILED,
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        if result != MavResult::MAV_RESULT_ACCEPTED {
            self.counters.refused += 1;
        }
        let mut out = vec![Outgoing::now(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            target_system: from.system_id as u8,
            target_component: from.component_id,
            ..Default::default()
        }))];
        out.extend(extra);
        out
    }

    fn release(
        &mut self,
        autopilot: &mut Autopilot,
        world: &mut World,
        extra: &mut Vec<Outgoing>,
    ) -> MavResult {
        match autopilot.release(world) {
            Ok(()) => {
                extra.push(status(
                    MavSeverity::MAV_SEVERITY_INFO,
                    GRIPPER_RELEASING_TEXT,
                ));
                MavResult::MAV_RESULT_ACCEPTED
            }
            Err(refusal) => {
                extra.push(status(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Gripper: {refusal}"),
                ));
                MavResult::MAV_RESULT_DENIED
            }
        }
    }

    /// The streamed messages that are due at the world's time, with their delivery delay.
    pub fn due(&mut self, autopilot: &Autopilot, world: &mut World) -> Vec<Outgoing> {
        let now = world.time_s();
        let mut out = Vec::new();
        if !self.released_said && world.payload() != &Payload::Carried {
            // ArduPilot's gripper says so once its servo has moved, not at the command.
            self.released_said = true;
            out.push(status(
                MavSeverity::MAV_SEVERITY_INFO,
                GRIPPER_RELEASED_TEXT,
            ));
        }
        for id in std::iter::once(HEARTBEAT_ID)
            .chain(STREAMED)
            .chain(ON_REQUEST)
        {
            let Some(period) = self.period_s(id) else {
                continue;
            };
            // On the multiples of its period since boot, as ArduPilot sends the messages of one
            // interval together: SIM_STATE goes out in the same burst as the stamped messages
            // of its instant. After a stall it catches up from now rather than bursting.
            let due = *self
                .next_due_s
                .entry(id)
                .or_insert_with(|| (now / period - 1e-6).ceil() * period);
            if now + 1e-9 >= due {
                let next = ((now / period + 1e-6).floor() + 1.0) * period;
                self.next_due_s.insert(id, next);
                out.extend(self.message(id, autopilot, world));
            }
        }
        out
    }

    /// One message by id, as the autopilot would report it now.
    fn message(&mut self, id: u32, autopilot: &Autopilot, world: &mut World) -> Option<Outgoing> {
        match id {
            1 | 24 | 147 | 49 | 242 | 245 => {
                Some(Outgoing::now(self.vehicle_status(id, autopilot, world)))
            }
            108 => Some(Outgoing::now(sitl::sim_state(world, &self.home))),
            36 => Some(Outgoing::now(sitl::servo_output(
                world,
                autopilot.armed(),
                autopilot.gripper_open(world),
            ))),
            HEARTBEAT_ID => Some(Outgoing::now(heartbeat(autopilot))),
            30 | 32 | 33 => {
                let (reading, delay_s) = world.read_state();
                let time_boot_ms = (reading.measured_at_s * 1e3) as u32;
                let p = reading.position_ned_m;
                let v = reading.velocity_ned_m_s;
                let message = match id {
                    30 => {
                        let (roll, pitch, yaw) = reading.ned_from_body.euler_angles();
                        let w = reading.body_rates_rad_s;
                        MavMessage::ATTITUDE(ATTITUDE_DATA {
                            time_boot_ms,
                            roll: roll as f32,
                            pitch: pitch as f32,
                            yaw: yaw as f32,
                            rollspeed: w.x as f32,
                            pitchspeed: w.y as f32,
                            yawspeed: w.z as f32,
                        })
                    }
                    32 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                        time_boot_ms,
                        x: p.x as f32,
                        y: p.y as f32,
                        z: p.z as f32,
                        vx: v.x as f32,
                        vy: v.y as f32,
                        vz: v.z as f32,
                    }),
                    _ => {
                        let wgs = self.home.to_wgs84(&p);
                        let (_, _, yaw) = reading.ned_from_body.euler_angles();
                        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                            time_boot_ms,
                            lat: deg_e7_from_deg(wgs.latitude_deg).unwrap_or_default(),
                            lon: deg_e7_from_deg(wgs.longitude_deg).unwrap_or_default(),
                            alt: mm_from_m(wgs.altitude_m),
                            relative_alt: mm_from_m(reading.height_above_ground_m),
                            vx: cm_s_from_m_s(v.x),
                            vy: cm_s_from_m_s(v.y),
                            vz: cm_s_from_m_s(v.z),
                            hdg: (yaw.to_degrees().rem_euclid(360.0) * 100.0).round() as u16,
                        })
                    }
                };
                Some(Outgoing { delay_s, message })
            }
            285 => {
                let (reading, delay_s) = world.read_gimbal();
                Some(Outgoing {
                    delay_s,
                    message: MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(gimbal_status(
                        &reading, self.mount,
                    )),
                })
            }
            _ => None,
        }
    }
}

mod messages;
mod sitl;
#[cfg(test)]
mod tests;
