//! The simulator service's loop: the world in real time, the camera on the frame topic, the
//! autopilot on MAVLink and the truth on its own topic.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Duration;

use mavlink::{MavHeader, Message};
use serde::{Deserialize, Serialize};
use trackdrop_bus::Transport;
use trackdrop_messages::{topics, ServiceState};
use trackdrop_runtime::{
    require, require_rate, ConfigError, Invalid, RunError, ServiceConfig, ServiceNode,
};
use trackdrop_sim::autopilot::Autopilot;
use trackdrop_sim::pace::{Cadence, RealTime};
use trackdrop_sim::scenario::{AutopilotSpec, Scenario};
use trackdrop_sim::world::World;

use crate::camera_out::CameraOut;
use crate::follow::ExternalConfig;
use crate::link::{Incoming, Links};
use crate::mav::{MavlinkFace, Outgoing, AUTOPILOT_COMPONENT};
use crate::truth::truth_message;

/// What one simulator process plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The vehicle, its autopilot, the world and the camera, in one.
    #[default]
    Whole,
    /// The vehicle and its autopilot only, on SITL-like serial ports: the half that an
    /// ArduPilot SITL replaces. No camera and no truth on the bus.
    Vehicle,
    /// The world and the camera over an external autopilot's vehicle (`[external]`).
    World,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The scenario file, relative to the config file's folder.
    pub scenario: PathBuf,
    pub truth_rate_hz: f64,
    /// Overrides the scenario's MAVLink endpoints (tests use free ports).
    pub tcp_listen: Option<String>,
    pub udp_send: Option<String>,
    /// Stops the service (exit 0) when the scenario's time is up; otherwise it holds the last
    /// state until stopped. The `world` role ignores it: an external autopilot's flight takes
    /// as long as it takes.
    pub stop_at_end: bool,
    pub role: Role,
    /// For the `vehicle` role: TCP ports as ArduPilot SITL's serial ports have them, each
    /// serving one client at a time (SERIAL0 5760 for the bridge, SERIAL1 5762 for the world).
    pub serial_ports: Vec<String>,
    pub external: ExternalConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scenario: "deploy/scenarios/drop-20m.toml".into(),
            truth_rate_hz: 50.0,
            tcp_listen: None,
            udp_send: None,
            stop_at_end: true,
            role: Role::default(),
            serial_ports: Vec::new(),
            external: ExternalConfig::default(),
        }
    }
}

impl ServiceConfig for SimConfig {
    fn validate(&self) -> Result<(), Invalid> {
        require_rate("truth_rate_hz", self.truth_rate_hz, 1000.0)?;
        if self.role == Role::World {
            self.external.validate().map_err(|e| e.within("external"))?;
        }
        require(
            self.serial_ports.is_empty() || self.role == Role::Vehicle,
            "serial_ports",
            &self.serial_ports,
            "serve the vehicle half only: set role = \"vehicle\"",
        )
    }

    fn resolve(&mut self, base: &Path) {
        self.scenario = base.join(&self.scenario);
    }
}

/// What a run ended with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSummary {
    pub sim_time_s: f64,
    pub frames: u64,
    pub miss_m: Option<f64>,
}

impl std::fmt::Display for SimSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "simulated {:.1} s, {} frames",
            self.sim_time_s, self.frames
        )?;
        match self.miss_m {
            Some(m) => write!(f, ", payload landed {m:.2} m from the target"),
            None => Ok(()),
        }
    }
}

struct Sender {
    face: MavlinkFace,
    links: Links,
    system_id: u8,
    sequence: u8,
    /// Messages waiting out their sensor latency, by send time.
    delayed: VecDeque<(f64, Outgoing)>,
}

impl Sender {
    /// The autopilot's MAVLink face on the scenario's endpoints, or on SITL-like serial ports.
    fn open(config: &SimConfig, spec: &AutopilotSpec) -> Result<Self, RunError> {
        let udp_send = config.udp_send.as_deref().unwrap_or(&spec.udp_send);
        let links = match config.serial_ports.as_slice() {
            [] => Links::open(
                config.tcp_listen.as_deref().unwrap_or(&spec.tcp_listen),
                udp_send,
            ),
            ports => Links::open_serial(ports, udp_send),
        }
        .map_err(|e| RunError::Unavailable(e.to_string()))?;
        Ok(Self {
            face: MavlinkFace::new(spec),
            links,
            system_id: spec.system_id,
            sequence: 0,
            delayed: VecDeque::new(),
        })
    }

    fn queue(&mut self, now_s: f64, outgoing: Vec<Outgoing>) {
        for out in outgoing {
            let at = now_s + out.delay_s;
            let index = self.delayed.partition_point(|(t, _)| *t <= at);
            self.delayed.insert(index, (at, out));
        }
    }

    /// A message not for this autopilot alone (a broadcast, or for another system) goes on to
    /// the other links as it came, as ArduPilot routes it (`MAVLink_routing.cpp`,
    /// `check_and_forward`): the bridge's CAMERA_TRACKING_GEO_STATUS reaches the ground station.
    fn route_onward(&mut self, incoming: &Incoming) {
        if incoming.message.target_system_id() == Some(self.system_id) {
            return;
        }
        let mut bytes = Vec::with_capacity(300);
        if mavlink::write_v2_msg(&mut bytes, incoming.header, &incoming.message).is_ok() {
            self.links.forward(&bytes, incoming.origin);
        }
    }

    fn flush(&mut self, now_s: f64) {
        while self.delayed.front().is_some_and(|(t, _)| *t <= now_s) {
            let (_, out) = self.delayed.pop_front().expect("checked above");
            let header = MavHeader {
                system_id: u32::from(self.system_id),
                component_id: AUTOPILOT_COMPONENT,
                sequence: self.sequence,
            };
            self.sequence = self.sequence.wrapping_add(1);
            let mut bytes = Vec::with_capacity(300);
            if mavlink::write_v2_msg(&mut bytes, header, &out.message).is_ok() {
                self.links.send(&bytes);
            }
        }
    }
}

pub fn run<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &SimConfig,
) -> Result<SimSummary, RunError> {
    let scenario = Scenario::load(&config.scenario).map_err(ConfigError::unusable)?;
    if config.role == Role::World {
        return crate::external::run(node, config, &scenario);
    }
    let mut sender = Sender::open(config, &scenario.autopilot)?;
    let world_on_bus = config.role == Role::Whole;
    let mut camera = match world_on_bus {
        true => Some(CameraOut::new(node, &scenario)?),
        false => None,
    };
    let mut truth = match world_on_bus {
        true => Some(node.outbox(topics::SIM_TRUTH)?),
        false => None,
    };

    let mut world = World::new(scenario.world.clone(), scenario.seed);
    let mut autopilot = Autopilot::new(scenario.airborne_at_start())
        .with_gripper_delay(scenario.autopilot.gripper_delay_s)
        .with_mount(scenario.autopilot.mount);
    let start_ns = node.now_ns();
    let stamp = |t_s: f64| start_ns + (t_s * 1e9) as u64;
    let mut truth_cadence = Cadence::new(config.truth_rate_hz);
    let pace = RealTime {
        step_s: scenario.step_s,
        end_s: scenario.duration_s,
    };
    node.set_state(ServiceState::Running)?;
    tracing::info!(
        scenario = %scenario.name,
        tcp = %sender.links.tcp_address().map(|a| a.to_string()).unwrap_or_default(),
        "simulating"
    );

    while !node.should_stop() {
        let wall_s = node.now_ns().saturating_sub(start_ns) as f64 * 1e-9;
        for incoming in sender.links.receive() {
            sender.route_onward(&incoming);
            let replies = sender.face.handle(
                incoming.header,
                &incoming.message,
                &mut autopilot,
                &mut world,
                sender.system_id,
            );
            sender.queue(world.time_s(), replies);
        }
        while pace.step_due(world.time_s(), wall_s) {
            let commands = autopilot.commands(&world, &scenario.mission, &scenario.gimbal_script);
            world.step(scenario.step_s, &commands);
            autopilot.actuate(&mut world);
            let t = world.time_s();
            let due = sender.face.due(&autopilot, &mut world);
            sender.queue(t, due);
            if let Some(camera) = camera.as_mut() {
                if let Some(exposure) = camera.exposure_due(t) {
                    camera.take(exposure, world.scene(), &world.true_pose())?;
                }
            }
            if let Some(truth) = truth.as_mut().filter(|_| truth_cadence.due(t)) {
                truth.publish(stamp(t), truth_message(&world.truth(), &stamp))?;
            }
        }
        let t = world.time_s();
        sender.flush(t);
        if let Some(camera) = camera.as_mut() {
            camera.publish_due(t, node, stamp)?;
        }
        node.keep_alive()?;
        if pace.ended(t) {
            if config.stop_at_end {
                break;
            }
            node.degrade(&"the scenario has ended")?;
        }
        std::thread::sleep(
            pace.until_next_step(t, wall_s)
                .min(node.until_next_beat())
                .min(Duration::from_millis(5)),
        );
    }
    let summary = SimSummary {
        sim_time_s: world.time_s(),
        frames: camera.as_ref().map_or(0, CameraOut::sent),
        miss_m: world.payload().impact().map(|i| i.miss_m),
    };
    tracing::info!(
        sim_time_s = summary.sim_time_s,
        frames = summary.frames,
        miss_m = ?summary.miss_m,
        mavlink_garbage = sender.links.garbage.load(std::sync::atomic::Ordering::Relaxed),
        commands = sender.face.counters.commands,
        refused = sender.face.counters.refused,
        "simulation done"
    );
    Ok(summary)
}
