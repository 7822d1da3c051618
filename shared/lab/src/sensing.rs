//! The pipeline's sensing half in-process, with the library code the services run: the
//! simulated autopilot's state and gimbal readings reach the geolocator's pose histories after
//! their latency, every frame is rendered and run through the colour detector, and the
//! geolocator's finished observations come out. `eval drops` closes the loop on them;
//! `eval fusion` scores them against the truth. Only the bus and MAVLink are left out.

use std::collections::VecDeque;
use std::sync::Arc;

use trackdrop_geolocation::{LocateConfig, Locator};
use trackdrop_messages::{Detections, GimbalState, Observation, UavState};
use trackdrop_perception::ColourDetector;
use trackdrop_render::{GroundTexture, SimCamera};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::world::World;

use crate::LabError;

/// Bus time of simulated time `t_s`: one second in, so that no stamp is zero.
pub fn ns(t_s: f64) -> u64 {
    (t_s * 1e9) as u64 + 1_000_000_000
}

/// The next item on its way that has arrived by `t_s`.
fn pop_arrived<T>(queue: &mut VecDeque<(f64, T)>, t_s: f64) -> Option<T> {
    if queue.front().is_some_and(|(at, _)| *at <= t_s) {
        queue.pop_front().map(|(_, item)| item)
    } else {
        None
    }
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
    camera_latency_s: f64,
    detector: ColourDetector,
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
    pub fn new(scenario: &Scenario) -> Result<Self, LabError> {
        Self::with_ground(scenario, SimCamera::ground_of(scenario)?)
    }

    /// Sensing over a ground texture shared with other runs.
    pub fn with_ground(scenario: &Scenario, ground: Arc<GroundTexture>) -> Result<Self, LabError> {
        Ok(Self {
            camera: SimCamera::with_ground(scenario, ground)?,
            camera_latency_s: scenario.camera.latency_s,
            detector: ColourDetector::default(),
            locator: Locator::new(&LocateConfig::default(), trackdrop_config::read_text)?,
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
        if let Some(index) = exposed {
            let image = self
                .camera
                .render(world.scene(), &world.true_pose(), index)?;
            let mut found = Detections {
                frame_seq: index,
                ..Default::default()
            };
            found.header.stamp_ns = now;
            trackdrop_perception::frame::keep_best(&mut found, &self.detector.detect(&image)?, 0.2);
            self.frames.push_back((t + self.camera_latency_s, found));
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
