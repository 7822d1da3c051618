//! The bridge's loop, one pass at a time: what came from the autopilot onto the bus, the
//! link's and the streams' health, the pipeline's commands onto the link, then what is due by
//! the clock (TIMESYNC, our heartbeat, the payload's status, the GCS's geo status).

use std::time::Duration;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::Message as _;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_mavlink::commands::{CommandQueue, QueueConfig};
use trackdrop_mavlink::engagement::{Engagement, EngagementConfig};
use trackdrop_mavlink::inbound::{Inbound, Receiver};
use trackdrop_mavlink::outbound;
use trackdrop_mavlink::payload::PayloadTracker;
use trackdrop_mavlink::schedule::{LinkWatch, Schedule, TimeRequests};
use trackdrop_mavlink::state::heading_rad;
use trackdrop_mavlink::streams::{StreamWatch, WatchConfig};
use trackdrop_mavlink::{BridgeConfig, Target};
use trackdrop_mavlink_link::{Incoming, Link};
use trackdrop_messages::{
    topics, CommandAck, GimbalRateCommand, GimbalState, GuidanceSetpoint, PayloadStatus,
    ReleaseCommand, ServiceState, Tracks, UavState, VehicleStatus,
};
use trackdrop_runtime::{Outbox, RunError, ServiceNode, SharedCounters};

use super::{mode_name, mount_pose, vehicle_status, Bridge, Sender};

/// The bus side of the bridge.
struct Ports<T: Transport> {
    uav_states: Outbox<T::Publisher<UavState>, UavState>,
    gimbal_states: Outbox<T::Publisher<GimbalState>, GimbalState>,
    vehicle_statuses: Outbox<T::Publisher<VehicleStatus>, VehicleStatus>,
    command_acks: Outbox<T::Publisher<CommandAck>, CommandAck>,
    payloads: Outbox<T::Publisher<PayloadStatus>, PayloadStatus>,
    rate_commands: T::Subscriber<GimbalRateCommand>,
    guidance: T::Subscriber<GuidanceSetpoint>,
    releases: T::Subscriber<ReleaseCommand>,
    tracks: T::Subscriber<Tracks>,
}

impl<T: Transport> Ports<T> {
    fn open(node: &ServiceNode<T>) -> Result<Self, RunError> {
        Ok(Self {
            uav_states: node.outbox(topics::UAV_STATE)?,
            gimbal_states: node.outbox(topics::GIMBAL_STATE)?,
            vehicle_statuses: node.outbox(topics::VEHICLE_STATUS)?,
            command_acks: node.outbox(topics::COMMAND_ACK)?,
            payloads: node.outbox(topics::PAYLOAD)?,
            rate_commands: node.subscriber(topics::GIMBAL_RATE_COMMAND)?,
            guidance: node.subscriber(topics::GUIDANCE_SETPOINT)?,
            releases: node.subscriber(topics::RELEASE_COMMAND)?,
            tracks: node.subscriber(topics::TRACKS)?,
        })
    }
}

/// What the loop keeps between passes: the latest inputs, the engagement, the autopilot's
/// conventions and clock as the receiver knows them, and when each periodic send is due.
struct Pass<'a> {
    bridge: Bridge<'a>,
    receiver: Receiver,
    engagement: Engagement,
    uav: Option<UavState>,
    gimbal: Option<GimbalState>,
    tracks: Option<Tracks>,
    unknown_logged: bool,
    schedule: Schedule,
}

pub fn run<T: Transport>(node: &mut ServiceNode<T>, config: &BridgeConfig) -> Result<(), RunError> {
    let mut pass = Pass::new(node, config)?;
    let mut ports = Ports::open(node)?;
    node.degrade(&"no heartbeat from the autopilot yet")?;
    while !node.should_stop() {
        let now = node.now_ns();
        let counters = node.counters().clone();
        pass.receive(node, &mut ports, &counters)?;
        let alive = pass.judge_link(node, now, &counters)?;
        pass.forward(node, &mut ports, alive, now, &counters)?;
        pass.send_due(&mut ports, alive, now)?;
        node.keep_alive()?;
        node.wait(
            &[
                ports.rate_commands.waker(),
                ports.guidance.waker(),
                ports.releases.waker(),
            ],
            Duration::from_millis(2),
        )?;
    }
    Ok(())
}

impl<'a> Pass<'a> {
    fn new<T: Transport>(
        node: &ServiceNode<T>,
        config: &'a BridgeConfig,
    ) -> Result<Self, RunError> {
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
        let bridge = Bridge {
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
            time_requests: TimeRequests::default(),
            link: LinkWatch::new(config.link_timeout_s),
        };
        let engagement = Engagement::new(
            EngagementConfig {
                guided_on_guidance: config.guided_on_guidance,
                guidance_gap_ns: (config.guidance_gap_s * 1e9) as u64,
                own_ids: (config.system_id, config.component_id),
                ..EngagementConfig::default()
            },
            target,
        );
        Ok(Self {
            bridge,
            receiver: Receiver::new(target, config.overrides()),
            engagement,
            uav: None,
            gimbal: None,
            tracks: None,
            unknown_logged: false,
            schedule: Schedule::new(config.geo_status_rate_hz),
        })
    }

    /// Everything the autopilot sent since the last pass, through the receiver onto the bus.
    fn receive<T: Transport>(
        &mut self,
        node: &ServiceNode<T>,
        ports: &mut Ports<T>,
        counters: &SharedCounters,
    ) -> Result<(), RunError> {
        while let Ok(Incoming {
            header,
            message,
            arrival_ns,
        }) = self.bridge.sender.link.inbox.try_recv()
        {
            let inbound = self.receiver.receive(&header, &message, arrival_ns);
            if inbound != Inbound::Foreign {
                counters.received();
                let good = !matches!(inbound, Inbound::Rejected(_));
                self.bridge
                    .streams
                    .arrived(message.message_id(), good, arrival_ns);
                if let MavMessage::SERVO_OUTPUT_RAW(servo) = &message {
                    self.bridge.payload.servo(servo, arrival_ns);
                }
            }
            self.on_inbound(node, ports, inbound, arrival_ns, counters)?;
        }
        let garbage = self
            .bridge
            .sender
            .link
            .garbage
            .swap(0, std::sync::atomic::Ordering::Relaxed);
        for _ in 0..garbage {
            counters.reject(&"bytes on the link that make no MAVLink message");
        }
        Ok(())
    }

    fn on_inbound<T: Transport>(
        &mut self,
        node: &ServiceNode<T>,
        ports: &mut Ports<T>,
        inbound: Inbound,
        arrival_ns: u64,
        counters: &SharedCounters,
    ) -> Result<(), RunError> {
        match inbound {
            Inbound::Uav(state) => {
                self.uav = Some(state);
                ports.uav_states.publish(state.header.stamp_ns, state)?
            }
            Inbound::Gimbal(state) => {
                self.gimbal = Some(state);
                ports.gimbal_states.publish(state.header.stamp_ns, state)?
            }
            Inbound::Heartbeat {
                custom_mode,
                armed,
                autopilot,
            } => {
                self.bridge.link.heartbeat(arrival_ns);
                if let Err(e) = autopilot {
                    if !std::mem::replace(&mut self.unknown_logged, true) {
                        tracing::error!("{e}; not guiding, gimbal state only as configured");
                    }
                }
                let autopilot = self.receiver.autopilot();
                if let Some(taken) = self
                    .engagement
                    .heartbeat(custom_mode, autopilot, arrival_ns)
                {
                    tracing::warn!(
                        mode = mode_name(autopilot, taken.mode).as_str(),
                        "the pilot took over: guidance stops until the operator authorizes again"
                    );
                }
                let status = vehicle_status(
                    &self.engagement,
                    &self.receiver,
                    custom_mode,
                    armed,
                    arrival_ns,
                );
                ports.vehicle_statuses.publish(arrival_ns, status)?;
            }
            Inbound::Ack { command, result } => {
                if let Some(event) = self
                    .bridge
                    .commands
                    .acknowledged(command, result, arrival_ns)
                {
                    self.bridge.settle(event, arrival_ns, counters);
                }
            }
            Inbound::Text { severity, text } => {
                tracing::info!(?severity, "autopilot: {text}");
                self.bridge.payload.text(&text, arrival_ns);
            }
            Inbound::TimeRequest { ts1 } => {
                let now = node.now_ns() as i64;
                self.bridge
                    .sender
                    .send(&outbound::timesync(now, ts1, self.bridge.sender.target));
            }
            Inbound::TimeAnswer {
                sent_ns,
                autopilot_ns,
            } if self.bridge.time_requests.ours(sent_ns) => {
                let before = self.receiver.time_source();
                match self.receiver.round_trip(sent_ns, autopilot_ns, arrival_ns) {
                    Ok(()) if before != self.receiver.time_source() => tracing::info!(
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
        Ok(())
    }

    /// Whether the link is alive; asks for the streams while it is, and says how healthy it
    /// and the streams are when the schedule says so.
    fn judge_link<T: Transport>(
        &mut self,
        node: &ServiceNode<T>,
        now: u64,
        counters: &SharedCounters,
    ) -> Result<bool, RunError> {
        let alive = self.bridge.link.alive(now);
        if alive {
            self.bridge.request_streams(now, counters);
        } else {
            self.bridge.streams.reset();
        }
        if self.schedule.health(now) {
            match self.bridge.degraded_because(now) {
                Some(why) => node.degrade(&why)?,
                None => node.set_state(ServiceState::Running)?,
            }
        }
        Ok(alive)
    }

    /// The pipeline's gimbal rates, guidance and release onto the link, through the
    /// engagement's rules, and the commands' retries and outcomes.
    fn forward<T: Transport>(
        &mut self,
        node: &ServiceNode<T>,
        ports: &mut Ports<T>,
        alive: bool,
        now: u64,
        counters: &SharedCounters,
    ) -> Result<(), RunError> {
        let mount = self
            .bridge
            .config
            .overrides()
            .mount(self.receiver.autopilot());
        let (bridge, engagement) = (&mut self.bridge, &mut self.engagement);
        let (uav, gimbal, receiver) = (&self.uav, &self.gimbal, &self.receiver);
        node.drain(&mut ports.rate_commands, |c| {
            if alive {
                let pose = mount_pose(uav.as_ref(), gimbal.as_ref());
                let actions = engagement.gimbal(&c, mount, pose.as_ref());
                bridge.act(actions, now, counters);
            }
        })?;
        node.drain(&mut ports.guidance, |g| {
            if alive {
                let heading = uav.as_ref().map(heading_rad);
                let actions = engagement.guidance(&g, heading, receiver.autopilot(), now);
                bridge.act(actions, now, counters);
            }
        })?;
        let mut release: Option<ReleaseCommand> = None;
        node.drain(&mut ports.releases, |r| release = Some(r))?;
        if let Some(r) = release {
            // Sent now, not at the top of this turn: the command may have been stamped after
            // it, and its status would say it was sent before it was asked for.
            bridge.release(&r, node.now_ns(), counters);
        }
        bridge.retry_commands(now, counters);
        for ack in bridge.acks.drain(..) {
            ports.command_acks.publish(ack.header.stamp_ns, ack)?;
        }
        let tracks = &mut self.tracks;
        node.drain(&mut ports.tracks, |t| *tracks = Some(t))?;
        Ok(())
    }

    /// What is due by the clock: the payload's status (at once when it changed), the GCS's geo
    /// status, our TIMESYNC request and our heartbeat.
    fn send_due<T: Transport>(
        &mut self,
        ports: &mut Ports<T>,
        alive: bool,
        now: u64,
    ) -> Result<(), RunError> {
        let bridge = &mut self.bridge;
        let due = self
            .schedule
            .sends(now, bridge.payload.take_changed(), alive);
        if due.payload {
            ports.payloads.publish(now, bridge.payload.status())?;
        }
        if let (true, Some(t), Some(u)) = (due.geo_status, &self.tracks, &self.uav) {
            bridge.sender.send(&outbound::geo_status(t, u));
        }
        if due.heartbeat {
            let request = outbound::timesync(0, now as i64, bridge.sender.target);
            if alive && bridge.sender.send(&request) {
                bridge.time_requests.sent(now);
            }
            bridge.sender.send(&outbound::companion_heartbeat());
        }
        Ok(())
    }
}
