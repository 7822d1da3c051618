//! The simulator service's loop: the world in real time, the camera on the frame topic, the
//! autopilot on MAVLink and the truth on its own topic.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use mavlink::MavHeader;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use trackdrop_bus::{FramePublisher, Transport};
use trackdrop_messages::{topics, FrameHeader, Header, PixelEncoding, ServiceState};
use trackdrop_runtime::{ConfigError, RunError, ServiceConfig, ServiceNode};
use trackdrop_sim::autopilot::Autopilot;
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::world::World;

use crate::link::Links;
use crate::mav::{MavlinkFace, Outgoing, AUTOPILOT_COMPONENT};
use crate::truth::truth_message;
use trackdrop_render::SimCamera;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The scenario file, relative to the working directory.
    pub scenario: PathBuf,
    pub truth_rate_hz: f64,
    /// Overrides the scenario's MAVLink endpoints (tests use free ports).
    pub tcp_listen: Option<String>,
    pub udp_send: Option<String>,
    /// Stops the service (exit 0) when the scenario's time is up; otherwise it holds the last
    /// state until stopped.
    pub stop_at_end: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scenario: "deploy/scenarios/drop-20m.toml".into(),
            truth_rate_hz: 50.0,
            tcp_listen: None,
            udp_send: None,
            stop_at_end: true,
        }
    }
}

impl ServiceConfig for SimConfig {
    fn validate(&self) -> Result<(), String> {
        if !(self.truth_rate_hz > 0.0 && self.truth_rate_hz <= 1000.0) {
            return Err(format!(
                "truth_rate_hz = {} is outside (0, 1000]",
                self.truth_rate_hz
            ));
        }
        Ok(())
    }
}

/// What a run ended with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSummary {
    pub sim_time_s: f64,
    pub frames: u64,
    pub miss_m: Option<f64>,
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
    fn queue(&mut self, now_s: f64, outgoing: Vec<Outgoing>) {
        for out in outgoing {
            let at = now_s + out.delay_s;
            let index = self.delayed.partition_point(|(t, _)| *t <= at);
            self.delayed.insert(index, (at, out));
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
    let scenario = Scenario::load(&config.scenario).map_err(|e| {
        RunError::Config(ConfigError::Invalid {
            path: Some(config.scenario.clone()),
            message: e.to_string(),
        })
    })?;
    let spec = &scenario.autopilot;
    let links = Links::open(
        config.tcp_listen.as_deref().unwrap_or(&spec.tcp_listen),
        config.udp_send.as_deref().unwrap_or(&spec.udp_send),
    )
    .map_err(|e| RunError::Unavailable(e.to_string()))?;
    let mut sender = Sender {
        face: MavlinkFace::new(spec),
        links,
        system_id: spec.system_id,
        sequence: 0,
        delayed: VecDeque::new(),
    };
    let mut camera = SimCamera::new(&scenario).map_err(|e| RunError::Failed(e.to_string()))?;
    let (width, height) = camera.size();
    let mut frames = node.bus().frame_publisher(
        topics::CAMERA_FRAME,
        (width * height * PixelEncoding::Bgr8.bytes_per_pixel()) as usize,
    )?;
    let mut truth = node.outbox(topics::SIM_TRUTH)?;

    let mut world = World::new(scenario.world.clone(), scenario.seed);
    let mut autopilot = Autopilot::new(scenario.airborne_at_start())
        .with_gripper_delay(scenario.autopilot.gripper_delay_s)
        .with_mount(scenario.autopilot.mount);
    let mut frame_rng = ChaCha8Rng::seed_from_u64(scenario.seed);
    frame_rng.set_stream(3);
    let start_ns = node.now_ns();
    let stamp = |t_s: f64| start_ns + (t_s * 1e9) as u64;
    let truth_period = 1.0 / config.truth_rate_hz;
    let mut next_truth_s = 0.0;
    let mut frames_sent = 0u64;
    let mut pending_frames: VecDeque<(f64, f64, Mat)> = VecDeque::new();
    let name = node.name();
    node.set_state(ServiceState::Running)?;
    tracing::info!(
        scenario = %scenario.name,
        tcp = %sender.links.tcp_address().map(|a| a.to_string()).unwrap_or_default(),
        "simulating"
    );

    while !node.should_stop() {
        let wall_s = node.now_ns().saturating_sub(start_ns) as f64 * 1e-9;
        let end = scenario.duration_s;
        for incoming in sender.links.receive() {
            let replies = sender.face.handle(
                incoming.header,
                &incoming.message,
                &mut autopilot,
                &mut world,
                sender.system_id,
            );
            sender.queue(world.time_s(), replies);
        }
        while world.time_s() + scenario.step_s <= wall_s.min(end) {
            let commands = autopilot.commands(&world, &scenario.mission, &scenario.gimbal_script);
            world.step(scenario.step_s, &commands);
            autopilot.actuate(&mut world);
            let t = world.time_s();
            let due = sender.face.due(&autopilot, &mut world);
            sender.queue(t, due);
            if let Some(exposure) = camera.exposure_due(t) {
                let drop = frame_rng.gen_bool(scenario.camera.drop_probability);
                if !drop {
                    let image = camera
                        .render(world.scene(), &world.true_pose(), exposure)
                        .map_err(|e| RunError::Failed(format!("rendering failed: {e}")))?;
                    let publish_at = t
                        + scenario.camera.latency_s
                        + scenario.camera.jitter_s * frame_rng.gen_range(0.0..=1.0);
                    pending_frames.push_back((publish_at, t, image));
                }
            }
            if t + 1e-9 >= next_truth_s {
                truth.publish(stamp(t), truth_message(&world.truth(), &stamp))?;
                next_truth_s += truth_period;
            }
        }
        let t = world.time_s();
        sender.flush(t);
        while pending_frames.front().is_some_and(|(at, _, _)| *at <= t) {
            let (_, exposure_s, image) = pending_frames.pop_front().expect("checked above");
            let header = FrameHeader::packed(
                Header {
                    stamp_ns: stamp(exposure_s),
                    seq: frames_sent,
                    source: name,
                },
                width,
                height,
                PixelEncoding::Bgr8,
            );
            let bytes = image
                .data_bytes()
                .map_err(|e| RunError::Failed(e.to_string()))?;
            let header = FrameHeader {
                published_ns: node.now_ns(),
                ..header
            };
            frames.publish_with(header, |_, buffer| buffer.copy_from_slice(bytes))?;
            frames_sent += 1;
            node.counters().published();
        }
        node.keep_alive()?;
        if t + scenario.step_s > end {
            if config.stop_at_end {
                break;
            }
            node.degrade(&"the scenario has ended")?;
        }
        let next_step = Duration::from_secs_f64((t + scenario.step_s - wall_s).max(0.0));
        std::thread::sleep(
            next_step
                .min(node.until_next_beat())
                .min(Duration::from_millis(5)),
        );
    }
    let summary = SimSummary {
        sim_time_s: world.time_s(),
        frames: frames_sent,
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
