//! The bridge: autopilot state onto the bus, the pipeline's commands onto MAVLink. This file
//! holds our end of the link and the command handling; `run` the loop.

mod run;

pub use run::run;

use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavResult};
use mavlink::MavHeader;
use nalgebra::Vector3;
use trackdrop_mavlink::commands::{CommandQueue, CommandRequest, Event};
use trackdrop_mavlink::engagement::{Action, Engagement};
use trackdrop_mavlink::gimbal::MountPose;
use trackdrop_mavlink::inbound::Receiver;
use trackdrop_mavlink::outbound::{self};
use trackdrop_mavlink::payload::PayloadTracker;
use trackdrop_mavlink::profile::Autopilot;
use trackdrop_mavlink::schedule::{LinkWatch, TimeRequests};
use trackdrop_mavlink::state::ned_from_body;
use trackdrop_mavlink::streams::{Stream, StreamWatch};
use trackdrop_mavlink::{BridgeConfig, Target};
use trackdrop_messages::{
    CommandAck, CommandOutcome, FixedStr, GimbalState, Name, ReleaseCommand, UavState,
    VehicleStatus,
};
use trackdrop_runtime::SharedCounters;

use trackdrop_mavlink_link::Link;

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
    time_requests: TimeRequests,
    link: LinkWatch,
}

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
        self.link
            .down_because(now)
            .or_else(|| self.streams.verdict(now))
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
