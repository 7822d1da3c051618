//! The bridge's loop: autopilot state onto the bus, the pipeline's commands onto MAVLink.

use std::collections::VecDeque;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{
    MavCmd, MavMessage, MavResult, CAMERA_TRACKING_GEO_STATUS_DATA, COMMAND_LONG_DATA,
    HEARTBEAT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA, TIMESYNC_DATA,
};
use mavlink::{MavHeader, Message as _};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_mavlink::commands::{CommandQueue, CommandRequest, Event, QueueConfig};
use trackdrop_mavlink::engagement::{Action, Engagement, EngagementConfig};
use trackdrop_mavlink::gimbal::MountPose;
use trackdrop_mavlink::inbound::{Inbound, Receiver};
use trackdrop_mavlink::link_budget::{ardupilot_own_flows, Direction, Flow, LinkBudget};
use trackdrop_mavlink::outbound::{self, ReleaseMethod};
use trackdrop_mavlink::payload::PayloadTracker;
use trackdrop_mavlink::profile::{Autopilot, GimbalAttitude, Overrides, PitchRateFrame};
use trackdrop_mavlink::state::{heading_rad, ned_from_body};
use trackdrop_mavlink::streams::{MessageKind, Stream, StreamRates, StreamWatch, WatchConfig};
use trackdrop_mavlink::Target;
use trackdrop_messages::{
    topics, CommandAck, CommandOutcome, FixedStr, GimbalState, Name, ReleaseCommand, ServiceState,
    Tracks, UavState, VehicleStatus,
};
use trackdrop_runtime::{RunError, ServiceConfig, ServiceNode, SharedCounters};

use trackdrop_mavlink_link::{Incoming, Link};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// `tcpout:HOST:PORT`, `udpin:ADDR:PORT`, `udpout:HOST:PORT` or `serial:DEVICE:BAUD`.
    pub connection: String,
    pub target_system: u8,
    pub target_component: u8,
    /// 0: every gimbal.
    pub gimbal_device_id: u8,
    /// Our own ids on the link (MAV_COMP_ID_ONBOARD_COMPUTER by default).
    pub system_id: u8,
    pub component_id: u8,
    /// What to ask the autopilot to send, and how often.
    pub streams: StreamRates,
    /// No heartbeat from the autopilot for this long: the link is lost, state goes stale.
    pub link_timeout_s: f64,
    pub reconnect_s: f64,
    /// Whose conventions apply; without it, the autopilot's heartbeat says.
    pub autopilot: Option<Autopilot>,
    /// How the mount's reported quaternion is referenced; without it, the autopilot's way.
    pub gimbal_attitude: Option<GimbalAttitude>,
    /// How the mount takes a pitch rate; without it, the autopilot's way.
    pub gimbal_pitch_rate: Option<PitchRateFrame>,
    pub release: ReleaseMethod,
    pub command_timeout_s: f64,
    pub command_retries: u32,
    /// How long a command answered IN_PROGRESS may take to its final answer.
    pub command_in_progress_s: f64,
    /// A release is sent, or sent again, only this long after the planner decided it: later,
    /// the payload would fall short of or beyond where the planner aimed (4 m/s closing makes
    /// 0.1 s 0.4 m), so a link that was down at the moment costs the drop, not the aim.
    pub release_valid_s: f64,
    /// Switch the autopilot to GUIDED when the planner starts sending guidance.
    pub guided_on_guidance: bool,
    /// Guidance silent this long ends an engagement (and, after a pilot's override, lets a
    /// new one begin).
    pub guidance_gap_s: f64,
    /// CAMERA_TRACKING_GEO_STATUS with the primary track to the GCS; 0 sends none.
    pub geo_status_rate_hz: f64,
    /// What the link budget counts of the bridge's own sends.
    pub link: LinkConfig,
}

/// The bridge forwards what the pipeline sends, at the pipeline's rates: the budget needs them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// The gimbal service commands once a camera frame.
    pub gimbal_command_hz: f64,
    /// The planner's rate.
    pub guidance_hz: f64,
    /// COMMAND_LONGs a second (mode requests, stream requests, their retries).
    pub commands_hz: f64,
    /// A serial link loaded past this share of its baud rate is refused by `--check`.
    pub max_load: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            gimbal_command_hz: 30.0,
            guidance_hz: 20.0,
            commands_hz: 2.0,
            max_load: 0.8,
        }
    }
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            connection: "tcpout:127.0.0.1:5760".into(),
            target_system: 1,
            target_component: 1,
            gimbal_device_id: 0,
            system_id: 1,
            component_id: 191,
            streams: StreamRates::default(),
            link_timeout_s: 2.0,
            reconnect_s: 0.5,
            autopilot: None,
            gimbal_attitude: None,
            gimbal_pitch_rate: None,
            release: ReleaseMethod::default(),
            command_timeout_s: 0.5,
            command_retries: 3,
            command_in_progress_s: 10.0,
            release_valid_s: 0.15,
            guided_on_guidance: true,
            guidance_gap_s: EngagementConfig::default().guidance_gap_ns as f64 * 1e-9,
            geo_status_rate_hz: 5.0,
            link: LinkConfig::default(),
        }
    }
}

impl BridgeConfig {
    /// What this config makes the link carry each way: ArduCopter's conventions and own
    /// traffic unless `autopilot` says otherwise (the bridge cannot know before its heartbeat).
    pub fn link_budget(&self) -> LinkBudget {
        let mount = self.autopilot.unwrap_or(Autopilot::ArduCopter).mount();
        let mut to_companion: Vec<Flow> = self
            .streams
            .streams()
            .iter()
            .map(|s| Flow::new(s.kind, s.rate_hz))
            .collect();
        to_companion.extend(ardupilot_own_flows(self.link.commands_hz));
        // The answers to our TIMESYNC a second.
        to_companion.push(Flow::new(MessageKind::of::<TIMESYNC_DATA>(), 1.0));
        let to_autopilot = vec![
            Flow::new(mount.rate_message.kind(), self.link.gimbal_command_hz),
            Flow::new(
                MessageKind::of::<SET_POSITION_TARGET_LOCAL_NED_DATA>(),
                self.link.guidance_hz,
            ),
            Flow::new(
                MessageKind::of::<CAMERA_TRACKING_GEO_STATUS_DATA>(),
                self.geo_status_rate_hz,
            ),
            Flow::new(MessageKind::of::<HEARTBEAT_DATA>(), 1.0),
            // Our TIMESYNC a second, and answers to the autopilot's.
            Flow::new(MessageKind::of::<TIMESYNC_DATA>(), 1.1),
            Flow::new(
                MessageKind::of::<COMMAND_LONG_DATA>(),
                self.link.commands_hz,
            ),
        ];
        LinkBudget {
            to_companion: Direction {
                flows: to_companion,
            },
            to_autopilot: Direction {
                flows: to_autopilot,
            },
        }
    }

    /// The baud rate of a `serial:DEVICE:BAUD` connection; `None` for a network link.
    fn serial_baud(&self) -> Result<Option<u32>, String> {
        let Some(serial) = self.connection.strip_prefix("serial:") else {
            return Ok(None);
        };
        let baud = serial.rsplit_once(':').map(|(_, b)| b).unwrap_or_default();
        match baud.parse::<u32>() {
            Ok(b) if b > 0 => Ok(Some(b)),
            _ => Err(format!(
                "connection = {:?}: a serial link is serial:DEVICE:BAUD",
                self.connection
            )),
        }
    }

    fn overrides(&self) -> Overrides {
        Overrides {
            autopilot: self.autopilot,
            gimbal_attitude: self.gimbal_attitude,
            gimbal_pitch_rate: self.gimbal_pitch_rate,
        }
    }
}

impl ServiceConfig for BridgeConfig {
    fn validate(&self) -> Result<(), String> {
        let prefixes = [
            "tcpout:",
            "tcpin:",
            "udpin:",
            "udpout:",
            "udpbcast:",
            "serial:",
        ];
        if !prefixes.iter().any(|p| self.connection.starts_with(p)) {
            return Err(format!(
                "connection = {:?} must start with one of {}",
                self.connection,
                prefixes.join(", ")
            ));
        }
        self.streams.validate()?;
        let link = [
            ("link.gimbal_command_hz", self.link.gimbal_command_hz),
            ("link.guidance_hz", self.link.guidance_hz),
            ("link.commands_hz", self.link.commands_hz),
            ("link.max_load", self.link.max_load),
        ];
        trackdrop_runtime::require_positive(&link)?;
        if let Some(baud) = self.serial_baud()? {
            self.link_budget().check(baud, self.link.max_load)?;
        }
        let positive = [
            ("link_timeout_s", self.link_timeout_s),
            ("reconnect_s", self.reconnect_s),
            ("command_timeout_s", self.command_timeout_s),
            ("command_in_progress_s", self.command_in_progress_s),
            ("release_valid_s", self.release_valid_s),
            ("guidance_gap_s", self.guidance_gap_s),
        ];
        trackdrop_runtime::require_positive(&positive)?;
        if !(self.geo_status_rate_hz.is_finite() && (0.0..=50.0).contains(&self.geo_status_rate_hz))
        {
            return Err(format!(
                "geo_status_rate_hz = {} is outside 0..50",
                self.geo_status_rate_hz
            ));
        }
        Ok(())
    }
}

/// Our end of the link: our ids and the sequence number.
struct Sender {
    link: Link,
    system_id: u8,
    component_id: u8,
    target: Target,
    sequence: u8,
}

impl Sender {
    /// Sends if connected; false if there is no link to send on.
    fn send(&mut self, message: &MavMessage) -> bool {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.link.send(&header, message)
    }

    fn command(&mut self, command: MavCmd, params: [f32; 7], confirmation: u8) -> bool {
        let message = outbound::command(command, params, self.target, confirmation);
        self.send(&message)
    }
}

struct Bridge<'a> {
    config: &'a BridgeConfig,
    sender: Sender,
    commands: CommandQueue,
    streams: StreamWatch,
    payload: PayloadTracker,
    /// Command outcomes to publish.
    acks: Vec<CommandAck>,
    /// Our last TIMESYNC requests' times, to know an answer for ours.
    time_requests: VecDeque<u64>,
    last_heartbeat_ns: Option<u64>,
}

/// How often the link's and the streams' health is judged.
const HEALTH_PERIOD_NS: u64 = 50_000_000;

/// What the release command is called in the log, the queue and the acknowledgements.
const RELEASE: &str = "release";

/// A command's fate in the log, and a refused one in the counters.
fn log(event: Event, counters: &SharedCounters) {
    match event {
        Event::Replaced { what, by } => {
            tracing::warn!(
                replaced = what,
                by,
                "a command was still waiting for its ACK"
            )
        }
        Event::ArrivedLate { what, late_ms } => counters.reject(&format_args!(
            "{what} arrived {late_ms} ms past its validity: not sent"
        )),
        Event::Expired { what, attempts } => counters.reject(&format_args!(
            "{what}: sent {attempts} times without an ACK, and now too late to send again"
        )),
        Event::GaveUp { what, attempts } => {
            tracing::error!(command = what, attempts, "no COMMAND_ACK; giving up")
        }
        Event::Acknowledged {
            what,
            result: MavResult::MAV_RESULT_ACCEPTED,
            ..
        } => tracing::info!(command = what, "accepted by the autopilot"),
        Event::Acknowledged {
            what,
            result: MavResult::MAV_RESULT_IN_PROGRESS,
            ..
        } => tracing::info!(command = what, "in progress on the autopilot"),
        Event::Acknowledged { what, result, .. } => {
            tracing::error!(command = what, ?result, "refused by the autopilot")
        }
    }
}

/// A stream request's answer in the log.
fn log_stream(stream: Stream, outcome: CommandOutcome) {
    let (name, rate_hz) = (stream.kind.name, stream.rate_hz);
    match outcome {
        CommandOutcome::Accepted => tracing::info!(stream = name, rate_hz, "stream accepted"),
        CommandOutcome::NoAnswer => {
            tracing::warn!(stream = name, "stream request never acknowledged")
        }
        outcome => tracing::warn!(stream = name, ?outcome, "stream refused"),
    }
}

impl Bridge<'_> {
    /// Where a command's event goes: a stream request's answer to the stream watch, the
    /// release's to the payload, every outcome to the bus, and each to the log.
    fn settle(&mut self, event: Event, now_ns: u64, counters: &SharedCounters) {
        let Some((what, outcome, attempts)) = event.outcome() else {
            return log(event, counters);
        };
        match self.streams.answered(what, outcome, now_ns) {
            Some(stream) => log_stream(stream, outcome),
            None => log(event, counters),
        }
        if what == RELEASE {
            self.payload.answered(outcome, now_ns);
        }
        let mut ack = CommandAck {
            what: FixedStr::truncated(what),
            outcome,
            attempts,
            ..Default::default()
        };
        ack.header.stamp_ns = now_ns;
        self.acks.push(ack);
    }

    /// Sends `request` and waits for its ACK; one that is already past `valid_until_ns` (the
    /// planner decided it too long ago) is counted and not sent (false).
    fn start_command(
        &mut self,
        request: CommandRequest,
        now: u64,
        valid_until_ns: Option<u64>,
        counters: &SharedCounters,
    ) -> bool {
        let sender = &mut self.sender;
        let event = self
            .commands
            .start(request, now, valid_until_ns, |c, p, k| {
                sender.command(c, p, k)
            });
        let sent = !matches!(event, Some(Event::ArrivedLate { .. }));
        if let Some(event) = event {
            self.settle(event, now, counters);
        }
        sent
    }

    fn retry_commands(&mut self, now: u64, counters: &SharedCounters) {
        let sender = &mut self.sender;
        let events = self.commands.retry(now, |c, p, k| sender.command(c, p, k));
        for event in events {
            self.settle(event, now, counters);
        }
    }

    /// Carries out what the engagement decided (only while the link is alive).
    fn act(&mut self, actions: Vec<Action>, now: u64, counters: &SharedCounters) {
        for action in actions {
            match action {
                Action::Send(message) => {
                    self.sender.send(&message);
                }
                Action::Command(request) => {
                    self.start_command(request, now, None, counters);
                }
                Action::Refused(why) => counters.reject(&why),
            }
        }
    }

    fn link_alive(&self, now: u64) -> bool {
        let timeout = (self.config.link_timeout_s * 1e9) as u64;
        self.last_heartbeat_ns
            .is_some_and(|t| now.saturating_sub(t) <= timeout)
    }

    /// Asks for the next stream, one at a time (see `streams`).
    fn request_streams(&mut self, now: u64, counters: &SharedCounters) {
        if let Some(request) = self.streams.next_request(now) {
            self.start_command(request, now, None, counters);
        }
    }

    /// The planner's release: sent unless decided too long ago, and followed to the payload.
    fn release(&mut self, command: &ReleaseCommand, now: u64, counters: &SharedCounters) {
        tracing::warn!(
            track = command.track_id,
            plan = command.plan_seq,
            predicted_miss_m = command.predicted_miss_m,
            "release command from the planner"
        );
        let (mav_command, params) = outbound::release(self.config.release);
        let valid_until = command.header.stamp_ns + (self.config.release_valid_s * 1e9) as u64;
        let request = CommandRequest {
            command: mav_command,
            params,
            what: RELEASE,
        };
        let sent = self.start_command(request, now, Some(valid_until), counters);
        self.payload.requested(command, sent.then_some(now));
    }

    /// Why the bridge cannot serve the pipeline, if it cannot.
    fn degraded_because(&mut self, now: u64) -> Option<String> {
        if !self.link_alive(now) {
            return Some(match self.last_heartbeat_ns {
                None => "no heartbeat from the autopilot yet".to_owned(),
                Some(_) => format!(
                    "no heartbeat from the autopilot for over {} s",
                    self.config.link_timeout_s
                ),
            });
        }
        self.streams.verdict(now)
    }
}

/// What the mount's rates are converted through: the latest attitude and gimbal yaw.
fn mount_pose(uav: Option<&UavState>, gimbal: Option<&GimbalState>) -> Option<MountPose> {
    let (uav, gimbal) = (uav?, gimbal?);
    Some(MountPose {
        ned_from_body: ned_from_body(uav),
        body_rates_rad_s: Vector3::from(uav.body_rates_rad_s),
        gimbal_yaw_rad: gimbal.yaw_rad,
    })
}

fn mode_name(autopilot: Option<Autopilot>, custom_mode: u32) -> Name {
    let name = autopilot
        .and_then(|a| a.mode_name(custom_mode))
        .unwrap_or("?");
    Name::new(name).unwrap_or_default()
}

/// What a heartbeat with `custom_mode` says of the vehicle, with the engagement's state.
fn vehicle_status(
    engagement: &Engagement,
    receiver: &Receiver,
    custom_mode: u32,
    armed: bool,
    now_ns: u64,
) -> VehicleStatus {
    let autopilot = receiver.autopilot();
    let last_override = engagement.last_override();
    let mut status = VehicleStatus {
        autopilot: autopilot.map_or_else(Default::default, Autopilot::kind),
        armed,
        custom_mode,
        mode: mode_name(autopilot, custom_mode),
        guided: autopilot.is_some_and(|a| a.guided_mode() == custom_mode),
        engaged: engagement.engaged(now_ns),
        pilot_override_ns: last_override.map_or(0, |o| o.at_ns),
        override_mode: last_override
            .map(|o| mode_name(autopilot, o.mode))
            .unwrap_or_default(),
        ..Default::default()
    };
    receiver.vehicle().fill(&mut status);
    status
}

pub fn run<T: Transport>(node: &mut ServiceNode<T>, config: &BridgeConfig) -> Result<(), RunError> {
    let link = Link::start(
        config.connection.clone(),
        Duration::from_secs_f64(config.reconnect_s),
        node.clock(),
    )
    .map_err(|e| RunError::Unavailable(format!("cannot start the MAVLink link: {e}")))?;
    let target = Target {
        system: config.target_system,
        component: config.target_component,
        gimbal_device_id: config.gimbal_device_id,
    };
    let mut bridge = Bridge {
        config,
        sender: Sender {
            link,
            system_id: config.system_id,
            component_id: config.component_id,
            target,
            sequence: 0,
        },
        commands: CommandQueue::new(QueueConfig {
            timeout_ns: (config.command_timeout_s * 1e9) as u64,
            retries: config.command_retries,
            in_progress_timeout_ns: (config.command_in_progress_s * 1e9) as u64,
        }),
        streams: StreamWatch::new(config.streams.streams(), WatchConfig::default()),
        payload: PayloadTracker::new(config.release),
        acks: Vec::new(),
        time_requests: VecDeque::new(),
        last_heartbeat_ns: None,
    };
    let overrides = config.overrides();
    let mut engagement = Engagement::new(
        EngagementConfig {
            guided_on_guidance: config.guided_on_guidance,
            guidance_gap_ns: (config.guidance_gap_s * 1e9) as u64,
            own_ids: (config.system_id, config.component_id),
            ..EngagementConfig::default()
        },
        target,
    );
    let mut uav_states = node.outbox(topics::UAV_STATE)?;
    let mut gimbal_states = node.outbox(topics::GIMBAL_STATE)?;
    let mut vehicle_statuses = node.outbox(topics::VEHICLE_STATUS)?;
    let mut command_acks = node.outbox(topics::COMMAND_ACK)?;
    let mut payloads = node.outbox(topics::PAYLOAD)?;
    let mut next_payload_ns = 0;
    let mut rate_commands = node.subscriber(topics::GIMBAL_RATE_COMMAND)?;
    let mut guidance = node.subscriber(topics::GUIDANCE_SETPOINT)?;
    let mut releases = node.subscriber(topics::RELEASE_COMMAND)?;
    let mut tracks_in = node.subscriber(topics::TRACKS)?;
    let (mut tracks, mut uav): (Option<Tracks>, Option<UavState>) = (None, None);
    let mut gimbal: Option<GimbalState> = None;
    let mut next_geo_status_ns = 0;
    let mut receiver = Receiver::new(target, overrides);
    let mut unknown_logged = false;
    let mut next_heartbeat_ns = 0;
    let mut next_health_ns = 0;
    node.degrade(&"no heartbeat from the autopilot yet")?;

    while !node.should_stop() {
        let now = node.now_ns();
        let counters = node.counters().clone();
        while let Ok(Incoming {
            header,
            message,
            arrival_ns,
        }) = bridge.sender.link.inbox.try_recv()
        {
            let inbound = receiver.receive(&header, &message, arrival_ns);
            if inbound != Inbound::Foreign {
                counters.received();
                let good = !matches!(inbound, Inbound::Rejected(_));
                bridge
                    .streams
                    .arrived(message.message_id(), good, arrival_ns);
                if let MavMessage::SERVO_OUTPUT_RAW(servo) = &message {
                    bridge.payload.servo(servo, arrival_ns);
                }
            }
            match inbound {
                Inbound::Uav(state) => {
                    uav = Some(state);
                    uav_states.publish(state.header.stamp_ns, state)?
                }
                Inbound::Gimbal(state) => {
                    gimbal = Some(state);
                    gimbal_states.publish(state.header.stamp_ns, state)?
                }
                Inbound::Heartbeat {
                    custom_mode,
                    armed,
                    autopilot,
                } => {
                    bridge.last_heartbeat_ns = Some(arrival_ns);
                    match autopilot {
                        Err(e) if !unknown_logged => {
                            tracing::error!("{e}; not guiding, gimbal state only as configured");
                            unknown_logged = true;
                        }
                        _ => {}
                    }
                    let autopilot = receiver.autopilot();
                    if let Some(taken) = engagement.heartbeat(custom_mode, autopilot, arrival_ns) {
                        tracing::warn!(
                            mode = mode_name(autopilot, taken.mode).as_str(),
                            "the pilot took over: guidance stops until the operator authorizes again"
                        );
                    }
                    let status =
                        vehicle_status(&engagement, &receiver, custom_mode, armed, arrival_ns);
                    vehicle_statuses.publish(arrival_ns, status)?;
                }
                Inbound::Ack { command, result } => {
                    if let Some(event) = bridge.commands.acknowledged(command, result, arrival_ns) {
                        bridge.settle(event, arrival_ns, &counters);
                    }
                }
                Inbound::Text { severity, text } => {
                    tracing::info!(?severity, "autopilot: {text}");
                    bridge.payload.text(&text, arrival_ns);
                }
                Inbound::TimeRequest { ts1 } => {
                    let now = node.now_ns() as i64;
                    bridge.sender.send(&outbound::timesync(now, ts1, target));
                }
                Inbound::TimeAnswer {
                    sent_ns,
                    autopilot_ns,
                } if bridge.time_requests.contains(&sent_ns) => {
                    let before = receiver.time_source();
                    match receiver.round_trip(sent_ns, autopilot_ns, arrival_ns) {
                        Ok(()) if before != receiver.time_source() => tracing::info!(
                            round_trip_ms = arrival_ns.saturating_sub(sent_ns) as f64 * 1e-6,
                            "the autopilot answers TIMESYNC: its clock is mapped by round trips"
                        ),
                        Ok(()) => {}
                        Err(e) => counters.reject(&e),
                    }
                }
                // Another system's round trip (a GCS sharing the link).
                Inbound::TimeAnswer { .. } => {}
                Inbound::Rejected(e) => counters.reject(&e),
                Inbound::Waiting | Inbound::Unused | Inbound::Foreign => {}
            }
        }
        for _ in 0..bridge
            .sender
            .link
            .garbage
            .swap(0, std::sync::atomic::Ordering::Relaxed)
        {
            counters.reject(&"bytes on the link that make no MAVLink message");
        }
        let alive = bridge.link_alive(now);
        if alive {
            bridge.request_streams(now, &counters);
        } else {
            bridge.streams.reset();
        }
        // The loop wakes for every message: judging the streams (and formatting a reason) a
        // few times a heartbeat period is enough.
        if now >= next_health_ns {
            match bridge.degraded_because(now) {
                Some(why) => node.degrade(&why)?,
                None => node.set_state(ServiceState::Running)?,
            }
            next_health_ns = now + HEALTH_PERIOD_NS;
        }

        let mount = overrides.mount(receiver.autopilot());
        node.drain(&mut rate_commands, |c| {
            if alive {
                let pose = mount_pose(uav.as_ref(), gimbal.as_ref());
                let actions = engagement.gimbal(&c, mount, pose.as_ref());
                bridge.act(actions, now, &counters);
            }
        })?;
        node.drain(&mut guidance, |g| {
            if alive {
                let heading = uav.as_ref().map(heading_rad);
                let actions = engagement.guidance(&g, heading, receiver.autopilot(), now);
                bridge.act(actions, now, &counters);
            }
        })?;
        let mut release: Option<ReleaseCommand> = None;
        node.drain(&mut releases, |r| release = Some(r))?;
        if let Some(r) = release {
            bridge.release(&r, now, &counters);
        }
        bridge.retry_commands(now, &counters);
        for ack in bridge.acks.drain(..) {
            command_acks.publish(ack.header.stamp_ns, ack)?;
        }
        if bridge.payload.take_changed() || now >= next_payload_ns {
            payloads.publish(now, bridge.payload.status())?;
            next_payload_ns = now + 1_000_000_000;
        }
        node.drain(&mut tracks_in, |t| tracks = Some(t))?;
        if config.geo_status_rate_hz > 0.0 && alive && now >= next_geo_status_ns {
            if let (Some(t), Some(u)) = (&tracks, &uav) {
                bridge.sender.send(&outbound::geo_status(t, u));
            }
            next_geo_status_ns = now + (1e9 / config.geo_status_rate_hz) as u64;
        }

        if now >= next_heartbeat_ns {
            if alive
                && bridge
                    .sender
                    .send(&outbound::timesync(0, now as i64, target))
            {
                if bridge.time_requests.len() == 8 {
                    bridge.time_requests.pop_front();
                }
                bridge.time_requests.push_back(now);
            }
            bridge.sender.send(&outbound::companion_heartbeat());
            next_heartbeat_ns = now + 1_000_000_000;
        }
        node.keep_alive()?;
        node.wait(
            &[rate_commands.waker(), guidance.waker(), releases.waker()],
            Duration::from_millis(2),
        )?;
    }
    Ok(())
}
