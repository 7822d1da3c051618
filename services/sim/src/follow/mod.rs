//! The world following an external autopilot: its vehicle's true state, its gimbal's joints
//! and its gripper's output, from MAVLink, onto the companion's clock. Pure: messages and
//! their arrival times in, the platform's track and events out; the link and the loop are in
//! `external`.
//!
//! ArduPilot SITL sends its physics' truth as SIM_STATE (`SIM::sim_state_send`,
//! `libraries/SITL/SITL.cpp`) when asked with SET_MESSAGE_INTERVAL. It carries no time: it
//! goes out in the same burst as the ATTITUDE, GIMBAL_DEVICE_ATTITUDE_STATUS and
//! SERVO_OUTPUT_RAW of that loop (the recorded ArduCopter: ATTITUDE first, SIM_STATE last,
//! within 6 ms), so it takes the time of the last message with a boot time that arrived just
//! before it, and its arrival otherwise. An autopilot without SIM_STATE is followed on its
//! estimate (ATTITUDE and LOCAL_POSITION_NED), with a warning.

mod config;
pub mod gripper;
mod origin;
pub mod params;

pub use config::{ExternalConfig, WindSource};

use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavMessage, ATTITUDE_DATA, GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
    GPS_GLOBAL_ORIGIN_DATA, HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA,
    SERVO_OUTPUT_RAW_DATA, SIM_STATE_DATA,
};
use mavlink::{MavHeader, Message as _, MessageData};
use nalgebra::{Quaternion, UnitQuaternion};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_geometry::GimbalJoints;
use trackdrop_mavlink::boot_clock::BootClock;
use trackdrop_mavlink::commands::{CommandQueue, Event as CommandEvent, QueueConfig};
use trackdrop_mavlink::gimbal::GimbalReader;
use trackdrop_mavlink::outbound;
use trackdrop_mavlink::payload::GRIPPER_RELEASING_TEXT;
use trackdrop_mavlink::profile::Autopilot as Profile;
use trackdrop_mavlink::state::StateAssembler;
use trackdrop_mavlink::streams::{MessageKind, Stream, StreamWatch, WatchConfig};
use trackdrop_mavlink::Target;
use trackdrop_messages::CommandOutcome;
use trackdrop_sim::track::{JointSample, PlatformTrack, TrueState};

use gripper::{GripperWatch, Reading};
use origin::physics_state;
use params::{SitlParams, Verdict};

/// A user component id (MAV_COMP_ID_USER66): no autopilot gives it a meaning, and it is not the
/// bridge's 191.
pub const WORLD_COMPONENT: u8 = 90;
/// A message this long after the last one with a boot time belongs to another burst.
const SAME_BURST_NS: u64 = 10_000_000;
/// Nothing heard this long after starting: say where the autopilot might be instead.
const SILENCE_NS: u64 = 5_000_000_000;
/// The autopilot said its gripper releases and the output has not moved this long after.
const GRIPPER_STILL_NS: u64 = 2_000_000_000;

/// Where the vehicle's state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TruthSource {
    Waiting,
    /// SIM_STATE: the simulator's physics.
    Physics,
    /// ATTITUDE and LOCAL_POSITION_NED: the autopilot's estimate stands in for the truth.
    Estimate,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The autopilot's EKF origin: the scene's NED origin, where the bridge's local frame has
    /// it too.
    Origin(Wgs84),
    /// What the autopilot's parameters say of its air and clock.
    Air(Verdict),
    /// The gripper opened: the payload falls from this state.
    Released(TrueState),
    /// Something the user should know, said once.
    Notice(String),
}

pub struct Follower {
    config: ExternalConfig,
    started_ns: u64,
    autopilot: Option<(Target, Profile)>,
    clock: BootClock,
    /// The last message with a boot time: its arrival, boot time and stamp.
    last_stamped: Option<(u64, u32, u64)>,
    truth: TruthSource,
    truth_deadline_ns: Option<u64>,
    estimate: StateAssembler,
    origin: Option<Home>,
    origin_moved_said: bool,
    home_checked: bool,
    track: PlatformTrack,
    gimbal: GimbalReader,
    gripper: GripperWatch,
    /// The last servo report that held the payload.
    held_ns: Option<u64>,
    /// The gripper's opening instant, waiting for the state after it.
    opening_ns: Option<u64>,
    releasing_said_ns: Option<u64>,
    gripper_noticed: bool,
    params: SitlParams,
    air_said: bool,
    streams: StreamWatch,
    commands: CommandQueue,
    heard: bool,
    silence_noticed: bool,
    unknown_said: bool,
    next_heartbeat_ns: u64,
}

fn stream<D: MessageData>(rate_hz: f64) -> Stream {
    Stream {
        kind: MessageKind::of::<D>(),
        rate_hz,
        required: true,
    }
}

impl Follower {
    pub fn new(config: ExternalConfig, started_ns: u64) -> Self {
        let rate = config.rate_hz;
        let streams = vec![
            // The truth first: its answer decides the estimate fallback.
            stream::<SIM_STATE_DATA>(rate),
            stream::<ATTITUDE_DATA>(rate),
            stream::<GIMBAL_DEVICE_ATTITUDE_STATUS_DATA>(rate),
            stream::<SERVO_OUTPUT_RAW_DATA>(rate),
            Stream {
                required: false,
                ..stream::<LOCAL_POSITION_NED_DATA>(rate)
            },
            Stream {
                required: false,
                ..stream::<GPS_GLOBAL_ORIGIN_DATA>(1.0)
            },
            Stream {
                required: false,
                ..stream::<HOME_POSITION_DATA>(1.0)
            },
        ];
        Self {
            config,
            started_ns,
            autopilot: None,
            clock: BootClock::default(),
            last_stamped: None,
            truth: TruthSource::Waiting,
            truth_deadline_ns: None,
            estimate: StateAssembler::new(200_000_000),
            origin: None,
            origin_moved_said: false,
            home_checked: false,
            track: PlatformTrack::default(),
            gimbal: GimbalReader::default(),
            gripper: GripperWatch::default(),
            held_ns: None,
            opening_ns: None,
            releasing_said_ns: None,
            gripper_noticed: false,
            params: SitlParams::default(),
            air_said: false,
            streams: StreamWatch::new(streams, WatchConfig::default()),
            commands: CommandQueue::new(QueueConfig {
                timeout_ns: 1_000_000_000,
                retries: 3,
                in_progress_timeout_ns: 5_000_000_000,
            }),
            heard: false,
            silence_noticed: false,
            unknown_said: false,
            next_heartbeat_ns: 0,
        }
    }

    pub fn track(&self) -> &PlatformTrack {
        &self.track
    }

    pub fn truth_source(&self) -> TruthSource {
        self.truth
    }

    pub fn origin(&self) -> Option<&Home> {
        self.origin.as_ref()
    }

    /// Why the world cannot render or drop yet, if it cannot.
    pub fn waiting_for(&mut self, now_ns: u64) -> Option<String> {
        if self.autopilot.is_none() {
            // Short enough for a heartbeat's reason; the log says the rest.
            if self.heard {
                return Some(format!(
                    "an autopilot of unknown conventions on {}",
                    self.config.connection
                ));
            }
            return Some(match self.silence_noticed {
                true => format!(
                    "nothing from {} for 5 s: another client on its port?",
                    self.config.connection
                ),
                false => format!("no autopilot heartbeat on {}", self.config.connection),
            });
        }
        if self.origin.is_none() {
            return Some("waiting for the autopilot's EKF origin (GPS_GLOBAL_ORIGIN)".into());
        }
        if self.track.latest_state().is_none() {
            return Some("waiting for the vehicle's state".into());
        }
        self.streams.verdict(now_ns)
    }

    /// The companion time of a boot time, learning the mapping from its arrival.
    fn stamp(&mut self, boot_ms: u32, arrival_ns: u64) -> u64 {
        let stamp = self.clock.stamp(boot_ms, arrival_ns);
        self.last_stamped = Some((arrival_ns, boot_ms, stamp));
        stamp
    }

    /// One message from the autopilot, arrived at `arrival_ns`.
    pub fn handle(
        &mut self,
        arrival_ns: u64,
        header: MavHeader,
        message: &MavMessage,
    ) -> Vec<Event> {
        let mut events = Vec::new();
        if let MavMessage::HEARTBEAT(h) = message {
            self.heartbeat(header, h, &mut events);
            return events;
        }
        let Some((target, profile)) = self.autopilot else {
            return events;
        };
        if header.system_id != u32::from(target.system) {
            return events;
        }
        let id = message.message_id();
        let good = match message {
            MavMessage::SIM_STATE(s) => self.sim_state(arrival_ns, s, &mut events),
            MavMessage::ATTITUDE(a) => {
                let stamp = self.stamp(a.time_boot_ms, arrival_ns);
                self.estimated_attitude(stamp, a)
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let stamp = self.stamp(p.time_boot_ms, arrival_ns);
                self.estimate.local_position(stamp, p).is_ok()
            }
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => {
                let stamp = self.stamp(g.time_boot_ms, arrival_ns);
                self.joints(stamp, g, profile)
            }
            MavMessage::SERVO_OUTPUT_RAW(s) => self.servo(arrival_ns, s, &mut events),
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                self.place(o, &mut events);
                true
            }
            MavMessage::HOME_POSITION(h) => {
                self.check_ground(h, &mut events);
                true
            }
            MavMessage::PARAM_VALUE(v) => {
                self.params.answered(v);
                true
            }
            MavMessage::STATUSTEXT(t) => {
                let text = t.text.to_str().unwrap_or_default();
                if text.starts_with(GRIPPER_RELEASING_TEXT) {
                    self.releasing_said_ns.get_or_insert(arrival_ns);
                }
                true
            }
            // Another client's answer (a port shared as the simulator's vehicle half shares
            // them) is not ours; ArduPilot answers on the command's own link only.
            MavMessage::COMMAND_ACK(ack)
                if ack.target_component == 0 || ack.target_component == WORLD_COMPONENT =>
            {
                if let Some(event) = self
                    .commands
                    .acknowledged(ack.command, ack.result, arrival_ns)
                {
                    self.settle(&event, arrival_ns, &mut events);
                }
                true
            }
            _ => true,
        };
        self.streams.arrived(id, good, arrival_ns);
        events
    }

    fn heartbeat(&mut self, header: MavHeader, h: &HEARTBEAT_DATA, events: &mut Vec<Event>) {
        // A GCS or another companion on the same link is not the autopilot.
        if h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID {
            return;
        }
        self.heard = true;
        if self.autopilot.is_some() {
            return;
        }
        match Profile::detect(h.autopilot, h.mavtype) {
            Ok(profile) => {
                let target = Target {
                    system: header.system_id as u8,
                    component: header.component_id,
                    gimbal_device_id: 0,
                };
                self.autopilot = Some((target, profile));
                events.push(Event::Notice(format!(
                    "following {profile:?} (system {}) on {}",
                    target.system, self.config.connection
                )));
            }
            Err(unknown) => {
                if !std::mem::replace(&mut self.unknown_said, true) {
                    events.push(Event::Notice(format!(
                        "{unknown}: the world cannot read its gimbal without its conventions"
                    )));
                }
            }
        }
    }

    fn sim_state(&mut self, arrival_ns: u64, s: &SIM_STATE_DATA, events: &mut Vec<Event>) -> bool {
        // The physics is there, placed or not yet: no estimate stands in for it.
        if self.truth != TruthSource::Physics {
            if self.truth == TruthSource::Estimate {
                events.push(Event::Notice(
                    "SIM_STATE arrived after all: following the physics from now on".into(),
                ));
            }
            self.truth = TruthSource::Physics;
            self.track = PlatformTrack::default();
            self.streams.set_required(SIM_STATE_DATA::ID, true);
            self.streams
                .set_required(LOCAL_POSITION_NED_DATA::ID, false);
        }
        let Some(origin) = self.origin else {
            return true;
        };
        match physics_state(s, &origin, self.burst_stamp(arrival_ns)) {
            Some(state) => self.track.push_state(state),
            None => false,
        }
    }

    /// A SIM_STATE's time: that of the burst it came in, or its arrival.
    fn burst_stamp(&self, arrival_ns: u64) -> u64 {
        match self.last_stamped {
            Some((at, _, stamp)) if arrival_ns.saturating_sub(at) <= SAME_BURST_NS => stamp,
            _ => arrival_ns,
        }
    }

    fn estimated_attitude(&mut self, stamp_ns: u64, a: &ATTITUDE_DATA) -> bool {
        let Ok(uav) = self.estimate.attitude(stamp_ns, a) else {
            // The attitude alone is good input; the estimate waits for a position.
            return a.roll.is_finite() && a.pitch.is_finite() && a.yaw.is_finite();
        };
        if self.truth == TruthSource::Estimate && self.origin.is_some() {
            let [w, x, y, z] = uav.ned_from_body_wxyz;
            self.track.push_state(TrueState {
                t_ns: stamp_ns,
                position_ned_m: uav.position_ned_m.into(),
                velocity_ned_m_s: uav.velocity_ned_m_s.into(),
                ned_from_body: UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
                body_rates_rad_s: uav.body_rates_rad_s.into(),
            });
        }
        true
    }

    fn joints(
        &mut self,
        stamp_ns: u64,
        status: &GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
        profile: Profile,
    ) -> bool {
        let attitude = self.track.latest_state().map(|s| s.ned_from_body);
        match self
            .gimbal
            .read(stamp_ns, status, profile.mount(), attitude)
        {
            Ok(state) => {
                self.track.push_joints(JointSample {
                    t_ns: stamp_ns,
                    joints: GimbalJoints {
                        yaw_rad: state.yaw_rad,
                        tilt_rad: state.tilt_rad,
                    },
                    roll_rad: state.roll_rad,
                });
                true
            }
            Err(rejected) => rejected.is_waiting(),
        }
    }

    fn servo(
        &mut self,
        arrival_ns: u64,
        s: &SERVO_OUTPUT_RAW_DATA,
        events: &mut Vec<Event>,
    ) -> bool {
        let boot_us = self.full_boot_us(s.time_usec);
        let stamp = self.stamp((boot_us / 1000) as u32, arrival_ns) + (boot_us % 1000) * 1000;
        match self.gripper.read(&self.config.gripper, s) {
            Reading::Held => self.held_ns = Some(stamp),
            // `time_usec` is when the report went out (`send_servo_output_raw`); the pulse
            // changed after the last report that held: halfway, within half a period.
            Reading::Opened => {
                self.opening_ns = Some(match self.held_ns {
                    Some(held) if held < stamp => held + (stamp - held) / 2,
                    _ => stamp,
                })
            }
            Reading::Undriven if !self.gripper_noticed => {
                self.gripper_noticed = true;
                events.push(Event::Notice(format!(
                    "servo output {} carries no pulse: the world's gripper channel is not the \
                     autopilot's gripper (its SERVOn_FUNCTION 28)",
                    self.config.gripper.channel
                )));
            }
            _ => {}
        }
        true
    }

    /// SERVO_OUTPUT_RAW's 32-bit microseconds since boot wrap every 71.6 minutes: in full, in
    /// the wrap nearest the last boot time seen (the first ones are taken as they are).
    fn full_boot_us(&self, time_usec: u32) -> u64 {
        const WRAP_US: u64 = 1 << 32;
        let us = u64::from(time_usec);
        let Some((_, last_ms, _)) = self.last_stamped else {
            return us;
        };
        let last = u64::from(last_ms) * 1000;
        let base = last - last % WRAP_US;
        [base.saturating_sub(WRAP_US), base, base + WRAP_US]
            .into_iter()
            .map(|b| b + us)
            .min_by_key(|candidate| candidate.abs_diff(last))
            .unwrap_or(us)
    }

    /// What is due now: the heartbeat, stream requests and their retries, parameter reads;
    /// and the events time brings (a release whose state has arrived, the fallbacks, the
    /// checks). `send` puts a message on the link and says whether it could.
    pub fn poll(&mut self, now_ns: u64, mut send: impl FnMut(&MavMessage) -> bool) -> Vec<Event> {
        let mut events = Vec::new();
        if now_ns >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now_ns + 1_000_000_000;
            send(&outbound::companion_heartbeat());
        }
        if !self.heard && !self.silence_noticed && now_ns > self.started_ns + SILENCE_NS {
            self.silence_noticed = true;
            events.push(Event::Notice(format!(
                "nothing heard from an autopilot on {} for 5 s; ArduPilot SITL serves one client \
                 per TCP port: is the bridge, MAVProxy or a GCS already on it?",
                self.config.connection
            )));
        }
        let Some((target, _)) = self.autopilot else {
            return events;
        };
        let mut command =
            |cmd, params, confirmation| send(&outbound::command(cmd, params, target, confirmation));
        for event in self.commands.retry(now_ns, &mut command) {
            self.settle(&event, now_ns, &mut events);
        }
        if let Some(request) = self.streams.next_request(now_ns) {
            if let Some(event) = self.commands.start(request, now_ns, None, &mut command) {
                self.settle(&event, now_ns, &mut events);
            }
        }
        for request in self
            .params
            .requests(now_ns, target.system, target.component)
        {
            send(&request);
        }
        if !self.air_said {
            if let Some(verdict) = self.params.verdict(now_ns) {
                self.air_said = true;
                events.push(Event::Air(verdict));
            }
        }
        self.fall_back(now_ns, &mut events);
        self.resolve_opening(now_ns, &mut events);
        self.check_gripper(now_ns, &mut events);
        events
    }

    fn settle(&mut self, event: &CommandEvent, now_ns: u64, events: &mut Vec<Event>) {
        let Some((what, outcome, _)) = event.outcome() else {
            return;
        };
        let Some(stream) = self.streams.answered(what, outcome, now_ns) else {
            return;
        };
        if stream.kind.id == SIM_STATE_DATA::ID {
            let wait = (self.config.truth_wait_s * 1e9) as u64;
            self.truth_deadline_ns = Some(match outcome {
                CommandOutcome::Accepted => now_ns + wait,
                _ => now_ns,
            });
        } else if outcome != CommandOutcome::Accepted && stream.required {
            events.push(Event::Notice(format!(
                "the autopilot refused the {} stream ({outcome:?})",
                stream.kind.name
            )));
        }
    }

    fn fall_back(&mut self, now_ns: u64, events: &mut Vec<Event>) {
        if self.truth != TruthSource::Waiting
            || self
                .truth_deadline_ns
                .is_none_or(|deadline| now_ns < deadline)
        {
            return;
        }
        self.truth = TruthSource::Estimate;
        self.streams.set_required(SIM_STATE_DATA::ID, false);
        self.streams.set_required(LOCAL_POSITION_NED_DATA::ID, true);
        events.push(Event::Notice(
            "the autopilot sends no SIM_STATE: following its estimate (ATTITUDE and \
             LOCAL_POSITION_NED), which stands in for the truth; the miss is measured against \
             where the autopilot thinks it was"
                .into(),
        ));
    }

    /// A gripper opening becomes a release once the state after it has arrived (the truth of
    /// its burst comes a moment later), or at the extrapolation limit.
    fn resolve_opening(&mut self, now_ns: u64, events: &mut Vec<Event>) {
        let Some(at) = self.opening_ns else {
            return;
        };
        let arrived = self.track.latest_state().is_some_and(|s| s.t_ns >= at);
        let overdue = now_ns > at + trackdrop_sim::track::MAX_EXTRAPOLATION_NS / 2;
        if !(arrived || overdue) {
            return;
        }
        self.opening_ns = None;
        match self.track.state_at(at) {
            Some(state) => events.push(Event::Released(state)),
            None => events.push(Event::Notice(
                "the gripper opened but the vehicle's state at that instant is not known: no \
                 payload falls"
                    .into(),
            )),
        }
    }

    fn check_gripper(&mut self, now_ns: u64, events: &mut Vec<Event>) {
        let Some(said) = self.releasing_said_ns else {
            return;
        };
        if self.gripper.opened() || self.gripper_noticed || now_ns < said + GRIPPER_STILL_NS {
            return;
        }
        self.gripper_noticed = true;
        events.push(Event::Notice(format!(
            "the autopilot says its gripper releases, but servo output {} has not reached {} us: \
             set [external.gripper] to the autopilot's gripper output (SERVOn_FUNCTION 28, \
             GRIP_RELEASE)",
            self.config.gripper.channel, self.config.gripper.release_pwm
        )));
    }
}

#[cfg(test)]
mod tests;
