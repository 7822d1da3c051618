//! The pipeline's sensing half in-process, with the library code the services run: the
//! simulated autopilot's state and gimbal readings reach the geolocator's pose histories after
//! their latency, every frame is rendered and run through the colour detector, and the
//! geolocator's finished observations come out. `eval drops` closes the loop on them;
//! `eval fusion` scores them against the truth. Only the bus and MAVLink are left out.

use std::collections::VecDeque;
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use trackdrop_geolocation::{CameraConfig, LocateConfig, Locator};
use trackdrop_messages::{Detections, GimbalState, Observation, UavState};
use trackdrop_perception::ColourDetector;
use trackdrop_render::{GroundTexture, SimCamera};
use trackdrop_sim::scenario::{CameraSpec, Scenario};
use trackdrop_sim::world::World;

use crate::inputs::InputErrors;
use crate::LabError;

/// Bus time of simulated time `t_s`: one second in, so that no stamp is zero.
pub fn ns(t_s: f64) -> u64 {
    (t_s * 1e9) as u64 + 1_000_000_000
}

/// The geolocator as the scenario's vehicle would be configured: its camera (the calibration
/// file, or the ideal pinhole), its gimbal mount and its ground.
pub fn locate_config(scenario: &Scenario) -> LocateConfig {
    let camera = &scenario.camera;
    LocateConfig {
        camera: CameraConfig {
            calibration: camera.calibration.clone(),
            width_px: camera.width_px,
            height_px: camera.height_px,
            focal_px: camera.focal_px,
        },
        mount: scenario.world.mount,
        ground_down_m: scenario.world.ground_down_m,
        ..LocateConfig::default()
    }
}

/// The next item on its way that has arrived by `t_s`.
fn pop_arrived<T>(queue: &mut VecDeque<(f64, T)>, t_s: f64) -> Option<T> {
    if queue.front().is_some_and(|(at, _)| *at <= t_s) {
        queue.pop_front().map(|(_, item)| item)
    } else {
        None
    }
}

/// What the camera renders for the detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Frames {
    /// Every pixel of every frame, as the simulator service renders them.
    Whole,
    /// Only the parts of each frame around the target and the distractors: the colour
    /// detector finds nothing on the bare ground, so it finds what it would in the whole
    /// frame, for a fraction of the rendering (the same 200 drops to the last digit).
    #[default]
    AroundPatches,
}

/// What one step sensed.
pub struct Sensed {
    /// The frame exposed at this step, if one was.
    pub exposed: Option<u64>,
    /// Observations the geolocator finished at this step.
    pub observations: Vec<Observation>,
}

pub struct Sensing {
    camera: SimCamera,
    /// How the frames reach the detector: their latency, jitter and losses.
    delivery: CameraSpec,
    /// Draws the frame losses and jitters, on a stream of the run's seed of its own.
    frame_rng: ChaCha8Rng,
    detector: ColourDetector,
    rendering: Frames,
    locator: Locator,
    state_every: u64,
    steps: u64,
    /// Readings and frames on their way, by arrival time.
    states: VecDeque<(f64, UavState)>,
    gimbals: VecDeque<(f64, GimbalState)>,
    frames: VecDeque<(f64, Detections)>,
    /// The latest readings that arrived, as the gimbal and planner services hold them.
    pub uav: Option<UavState>,
    pub gimbal: Option<GimbalState>,
}

impl Sensing {
    /// Every frame reaches the detector after the camera's latency.
    pub fn new(scenario: &Scenario) -> Result<Self, LabError> {
        let ground = SimCamera::ground_of(scenario)?;
        Self::with_ground(scenario, ground, Frames::Whole, &InputErrors::ORACLE)
    }

    /// Sensing over a ground texture shared with other runs, its frames rendered as `frames`
    /// and delivered as `inputs` say.
    pub fn with_ground(
        scenario: &Scenario,
        ground: Arc<GroundTexture>,
        frames: Frames,
        inputs: &InputErrors,
    ) -> Result<Self, LabError> {
        let mut frame_rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        frame_rng.set_stream(12);
        Ok(Self {
            camera: SimCamera::with_ground(scenario, ground)?,
            delivery: inputs.camera(&scenario.camera),
            frame_rng,
            detector: ColourDetector::default(),
            rendering: frames,
            locator: Locator::new(&locate_config(scenario), trackdrop_config::read_text)?,
            // The autopilot bridge's 50 Hz.
            state_every: ((0.02 / scenario.step_s).round() as u64).max(1),
            steps: 0,
            states: VecDeque::new(),
            gimbals: VecDeque::new(),
            frames: VecDeque::new(),
            uav: None,
            gimbal: None,
        })
    }

    /// Senses the world as it is now, once per physics step.
    pub fn step(&mut self, world: &mut World) -> Result<Sensed, LabError> {
        let t = world.time_s();
        let now = ns(t);
        if self.steps % self.state_every == 0 {
            let (r, state_delay_s) = world.read_state();
            let (g, gimbal_delay_s) = world.read_gimbal();
            let q = r.ned_from_body;
            let mut u = UavState {
                position_ned_m: r.position_ned_m.into(),
                velocity_ned_m_s: r.velocity_ned_m_s.into(),
                height_above_ground_m: r.height_above_ground_m,
                ned_from_body_wxyz: [q.w, q.i, q.j, q.k],
                body_rates_rad_s: r.body_rates_rad_s.into(),
                ..Default::default()
            };
            u.header.stamp_ns = ns(r.measured_at_s);
            let mut gs = GimbalState {
                yaw_rad: g.joints.yaw_rad,
                tilt_rad: g.joints.tilt_rad,
                yaw_rate_rad_s: g.rates.yaw_rad_s,
                tilt_rate_rad_s: g.rates.tilt_rad_s,
                ..Default::default()
            };
            gs.header.stamp_ns = ns(g.measured_at_s);
            self.states.push_back((t + state_delay_s, u));
            self.gimbals.push_back((t + gimbal_delay_s, gs));
        }
        self.steps += 1;
        // Out-of-order samples are refused by the histories, as on the bus.
        while let Some(u) = pop_arrived(&mut self.states, t) {
            let _ = self.locator.add_uav(&u, now);
            self.uav = Some(u);
        }
        while let Some(g) = pop_arrived(&mut self.gimbals, t) {
            let _ = self.locator.add_gimbal(&g, now);
            self.gimbal = Some(g);
        }
        let exposed = self.camera.exposure_due(t);
        let delivery = &self.delivery;
        let rng = &mut self.frame_rng;
        if let Some(index) = exposed.filter(|_| !delivery.loses_frame(rng)) {
            let (scene, pose) = (world.scene(), world.true_pose());
            let blobs = match self.rendering {
                Frames::Whole => self
                    .detector
                    .detect(&self.camera.render(scene, &pose, index)?)?,
                Frames::AroundPatches => {
                    // The opening's reach, and a pixel more.
                    let margin_px = self.detector.open_px.max(1) + 1;
                    let parts = self.camera.render_regions(scene, &pose, index, margin_px)?;
                    self.detector.detect_parts(&parts)?
                }
            };
            let mut found = Detections {
                frame_seq: index,
                ..Default::default()
            };
            found.header.stamp_ns = now;
            trackdrop_perception::frame::keep_best(&mut found, &blobs, 0.2);
            let arrival_s = t + delivery.latency_s + delivery.jitter_draw_s(rng);
            self.frames.push_back((arrival_s, found));
        }
        while let Some(d) = pop_arrived(&mut self.frames, t) {
            self.locator.add_detections(d, now);
        }
        // A frame the geolocator cannot place (no pose history yet, a ray above the horizon)
        // is what a missed detection is to the evaluations.
        let observations = self
            .locator
            .ready(now)
            .into_iter()
            .flat_map(|result| result.into_iter().flatten())
            .collect();
        Ok(Sensed {
            exposed,
            observations,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use std::path::Path;

    use nalgebra::Vector3;
    use trackdrop_sim::autopilot::Autopilot;

    use super::*;

    pub(crate) fn drop_20m() -> Scenario {
        Scenario::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/scenarios/drop-20m.toml"
        )))
        .unwrap()
    }

    /// The first `seconds` of `scenario`'s sensing, its mission flown by the simulated
    /// autopilot: each step's observations, with where the target truly was at the step.
    pub(crate) fn sense(
        scenario: &Scenario,
        seconds: f64,
        seen: impl FnMut(Vector3<f64>, Vec<Observation>),
    ) {
        sense_with(scenario, seconds, Sensing::new(scenario).unwrap(), seen);
    }

    fn sense_with(
        scenario: &Scenario,
        seconds: f64,
        mut sensing: Sensing,
        mut seen: impl FnMut(Vector3<f64>, Vec<Observation>),
    ) {
        let mut world = World::new(scenario.world.clone(), scenario.seed);
        let mut autopilot = Autopilot::new(scenario.airborne_at_start());
        while world.time_s() < seconds {
            let target = world.truth().target_ned_m;
            seen(target, sensing.step(&mut world).unwrap().observations);
            let commands = autopilot.commands(&world, &scenario.mission, &scenario.gimbal_script);
            world.step(scenario.step_s, &commands);
        }
    }

    /// The horizontal distance of each observation from the true target, over the first 2 s.
    fn misses_m(scenario: &Scenario) -> Vec<f64> {
        let mut misses = Vec::new();
        sense(scenario, 2.0, |target, observations| {
            for o in observations {
                let d = nalgebra::Vector2::new(o.point_ned_m[0], o.point_ned_m[1]) - target.xy();
                misses.push(d.norm());
            }
        });
        misses
    }

    #[test]
    fn frames_rendered_around_the_patches_sense_what_whole_frames_sense() {
        // The camera swept in circles around the target, so that its frames are smeared and
        // the parts grow with the smear.
        let mut scenario = drop_20m();
        scenario.gimbal_script = trackdrop_sim::script::GimbalScript::LookAt {
            gain_per_s: 3.0,
            scan_amplitude_rad: 0.08,
            scan_frequency_hz: 1.5,
        };
        let observed = |frames: Frames| {
            let ground = SimCamera::ground_of(&scenario).unwrap();
            let sensing =
                Sensing::with_ground(&scenario, ground, frames, &InputErrors::REALISTIC).unwrap();
            let mut seen = Vec::new();
            sense_with(&scenario, 3.0, sensing, |_, o| seen.extend(o));
            seen
        };
        let whole = observed(Frames::Whole);
        assert!(whole.len() > 20, "{}", whole.len());
        // Bit for bit: Debug prints every f64 exactly.
        assert_eq!(
            format!("{:?}", observed(Frames::AroundPatches)),
            format!("{whole:?}")
        );
    }

    #[test]
    fn the_locator_takes_the_scenarios_mount_not_a_default_one() {
        let level = drop_20m();
        // The gimbal's base pitched 5 degrees on the airframe: a locator with a level mount
        // would put the target metres off along the slant ray.
        let mut pitched = level.clone();
        pitched.world.mount.body_from_base =
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 5f64.to_radians(), 0.0);
        let mean = |misses: Vec<f64>| {
            assert!(misses.len() > 5, "{misses:?}");
            misses.iter().sum::<f64>() / misses.len() as f64
        };
        let (level_m, pitched_m) = (mean(misses_m(&level)), mean(misses_m(&pitched)));
        assert!(
            pitched_m < level_m + 0.5,
            "pitched mount {pitched_m} m from the target, level {level_m} m"
        );
    }
}
