//! The `world` role's loop: the scene and the camera over an external autopilot's vehicle.
//! The follower turns the autopilot's messages into the vehicle's track; the scene's clock is
//! the companion's, and it never runs past an exposure whose pose has not arrived yet (the
//! truth of an instant comes a few milliseconds after it), nor past a release, so that each
//! frame and the fall start at their own instants.

use std::time::Duration;

use mavlink::MavHeader;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use trackdrop_bus::{Publisher, Transport};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_mavlink_link::Link;
use trackdrop_messages::{topics, ServiceState, SimTruth};
use trackdrop_runtime::{ConfigError, Outbox, RunError, ServiceNode};
use trackdrop_sim::pace::Cadence;
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::scene::Scene;
use trackdrop_sim::track::{TrueState, MAX_EXTRAPOLATION_NS};
use trackdrop_sim::wind::WindModel;

use crate::camera_out::{CameraOut, Exposure};
use crate::follow::params::Verdict;
use crate::follow::{Event, Follower, WindSource, WORLD_COMPONENT};
use crate::service::{SimConfig, SimSummary};
use crate::truth::truth_message;

/// The autopilot's wind and the scenario's may differ this much under `wind = "scenario"`.
const WIND_TOLERANCE_M_S: f64 = 0.5;

/// The scene over the followed vehicle, with what is due in it: the next exposure, a release
/// whose instant the scene has not reached, and the truth's schedule.
struct World<'a, T: Transport> {
    scenario: &'a Scenario,
    scene: Scene,
    rng: ChaCha8Rng,
    camera: CameraOut<T>,
    truth: Outbox<T::Publisher<SimTruth>, SimTruth>,
    truth_cadence: Cadence,
    exposure: Option<Exposure>,
    release: Option<TrueState>,
    unrendered: u64,
}

pub fn run<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &SimConfig,
    scenario: &Scenario,
) -> Result<SimSummary, RunError> {
    let external = &config.external;
    let link = Link::start(
        external.connection.clone(),
        Duration::from_millis(500),
        node.clock(),
    )
    .map_err(|e| RunError::Unavailable(format!("{}: {e}", external.connection)))?;
    let start_ns = node.now_ns();
    let mut follower = Follower::new(external.clone(), start_ns);
    // Companion time of the scene's zero.
    let mut zero_ns = external
        .scene_starts_at_height_m
        .is_none()
        .then_some(start_ns);
    let mut world = World::new(node, config, scenario)?;
    let mut header = MavHeader {
        system_id: 1,
        component_id: WORLD_COMPONENT,
        sequence: 0,
    };
    tracing::info!(
        scenario = %scenario.name,
        autopilot = %external.connection,
        "following an external autopilot"
    );
    while !node.should_stop() {
        let now = node.now_ns();
        let mut events = Vec::new();
        for incoming in link.inbox.try_iter() {
            events.extend(follower.handle(incoming.arrival_ns, incoming.header, &incoming.message));
        }
        events.extend(follower.poll(now, |message| {
            header.sequence = header.sequence.wrapping_add(1);
            link.send(&header, message)
        }));
        for event in events {
            world.apply(event, external.wind)?;
        }
        if zero_ns.is_none() {
            zero_ns = scene_start(&follower, external.scene_starts_at_height_m);
        }
        let Some(zero) = zero_ns else {
            let why = follower.waiting_for(now).unwrap_or_else(|| {
                format!(
                    "the scene starts when the vehicle climbs above {} m",
                    external.scene_starts_at_height_m.unwrap_or_default()
                )
            });
            node.degrade(&why)?;
            node.keep_alive()?;
            std::thread::sleep(node.until_next_beat().min(Duration::from_millis(5)));
            continue;
        };
        world.advance(node, &follower, zero, now)?;
        match follower.waiting_for(now) {
            Some(why) => node.degrade(&why)?,
            None => node.set_state(ServiceState::Running)?,
        }
        node.keep_alive()?;
        std::thread::sleep(node.until_next_beat().min(Duration::from_millis(2)));
    }
    let summary = world.summary();
    tracing::info!(
        sim_time_s = summary.sim_time_s,
        frames = summary.frames,
        unrendered = world.unrendered,
        miss_m = ?summary.miss_m,
        mavlink_garbage = link.garbage.load(std::sync::atomic::Ordering::Relaxed),
        "following done"
    );
    Ok(summary)
}

impl<'a, T: Transport> World<'a, T> {
    fn new(
        node: &ServiceNode<T>,
        config: &SimConfig,
        scenario: &'a Scenario,
    ) -> Result<Self, RunError> {
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        rng.set_stream(1);
        Ok(Self {
            scenario,
            scene: Scene::new(&scenario.world),
            rng,
            camera: CameraOut::new(node, scenario)?,
            truth: node.outbox(topics::SIM_TRUTH)?,
            truth_cadence: Cadence::new(config.truth_rate_hz),
            exposure: None,
            release: None,
            unrendered: 0,
        })
    }

    /// What the follower saw: the scene placed, its air settled, the gripper opened.
    fn apply(&mut self, event: Event, wind: WindSource) -> Result<(), RunError> {
        match event {
            Event::Origin(origin) => {
                tracing::info!(
                    latitude_deg = origin.latitude_deg,
                    longitude_deg = origin.longitude_deg,
                    altitude_m = origin.altitude_m,
                    "the scene is placed at the autopilot's EKF origin"
                );
                check_scenario_home(&self.scenario.autopilot.home, &origin);
            }
            Event::Air(verdict) => adopt_air(verdict, wind, &mut self.scene)?,
            Event::Released(state) => {
                tracing::info!(
                    height_m = -state.position_ned_m.z,
                    speed_m_s = state.velocity_ned_m_s.norm(),
                    "the gripper opened: the payload falls"
                );
                self.release = Some(state);
            }
            Event::Notice(text) => tracing::warn!("{text}"),
        }
        Ok(())
    }

    /// The scene up to now (`zero` is the companion time of its zero), stopping at the
    /// release and at the exposure, which is rendered once the vehicle's pose for it is in
    /// (or could only be extrapolated); then the frames due go out.
    fn advance(
        &mut self,
        node: &ServiceNode<T>,
        follower: &Follower,
        zero: u64,
        now: u64,
    ) -> Result<(), RunError> {
        let t_of = |ns: u64| ns.saturating_sub(zero) as f64 * 1e-9;
        let stamp = |t_s: f64| zero + (t_s * 1e9) as u64;
        let t_now = t_of(now);
        if self.exposure.is_none() {
            self.exposure = self.camera.exposure_due(t_now);
        }
        loop {
            let mut until = t_now;
            if let Some(e) = self.exposure {
                until = until.min(e.t_s);
            }
            if let Some(r) = self.release {
                until = until.min(t_of(r.t_ns));
            }
            self.scene
                .advance_to(until, self.scenario.step_s, &mut self.rng);
            publish_truth(
                &self.scene,
                follower,
                &mut self.truth_cadence,
                &stamp,
                &mut self.truth,
            )?;
            if let Some(r) = self
                .release
                .filter(|r| t_of(r.t_ns) <= self.scene.time_s() + 1e-9)
            {
                self.scene
                    .release(t_of(r.t_ns), r.position_ned_m, r.velocity_ned_m_s);
                self.release = None;
                continue;
            }
            let Some(e) = self
                .exposure
                .filter(|e| e.t_s <= self.scene.time_s() + 1e-9)
            else {
                break;
            };
            let at = stamp(e.t_s);
            let arrived = follower
                .track()
                .latest_state()
                .is_some_and(|s| s.t_ns >= at);
            if !arrived && now < at + MAX_EXTRAPOLATION_NS {
                break;
            }
            match follower.track().pose_at(at) {
                Some(pose) => self.camera.take(e, &self.scene, &pose)?,
                None => self.unrendered += 1,
            }
            self.exposure = None;
        }
        self.camera.publish_due(t_now, node, stamp)
    }

    fn summary(&self) -> SimSummary {
        SimSummary {
            sim_time_s: self.scene.time_s(),
            frames: self.camera.sent(),
            miss_m: self.scene.payload().impact().map(|i| i.miss_m),
        }
    }
}

/// The scenario's home against where the autopilot put its origin: the scene goes to the
/// origin either way (the bridge's local frame is there), but a scenario written for another
/// place says so.
fn check_scenario_home(home: &Wgs84, origin: &Wgs84) {
    let off = Home(*origin).to_ned(home);
    if off.xy().norm() > 1.0 || off.z.abs() > 2.0 {
        tracing::warn!(
            "the scenario's home ({:.6}, {:.6}, {:.1} m) is {:.0} m from the autopilot's EKF \
             origin ({:.6}, {:.6}, {:.1} m); the scene is placed at the origin (start SITL with \
             --home at the scenario's)",
            home.latitude_deg,
            home.longitude_deg,
            home.altitude_m,
            off.norm(),
            origin.latitude_deg,
            origin.longitude_deg,
            origin.altitude_m
        );
    }
}

/// The scene's zero: the first state above `height_m`, once the vehicle has climbed there.
fn scene_start(follower: &Follower, height_m: Option<f64>) -> Option<u64> {
    let state = follower.track().latest_state()?;
    (-state.position_ned_m.z >= height_m?).then_some(state.t_ns)
}

/// The scene's air from the autopilot's parameters, or a refusal that says what differs.
fn adopt_air(verdict: Verdict, source: WindSource, scene: &mut Scene) -> Result<(), RunError> {
    let scenario = scene.wind().mean_ned_m_s;
    let show = |w: Vector3<f64>| format!("({:.1}, {:.1}, {:.1}) m/s NED", w.x, w.y, w.z);
    match (verdict, source) {
        (Verdict::Refused(why), _) => Err(unfollowable(why)),
        (Verdict::Unknown, _) => {
            tracing::warn!(
                "the autopilot has no SIM_ parameters: its wind cannot be checked; the payload \
                 falls through the scenario's {}",
                show(scenario)
            );
            Ok(())
        }
        (Verdict::Simulated(air), WindSource::Autopilot) => {
            if air.turbulence > 0.0 {
                tracing::warn!(
                    turbulence = air.turbulence,
                    "the autopilot's wind is turbulent (SIM_WIND_TURB); the payload falls \
                     through its mean and the scenario's gusts, not the autopilot's"
                );
            }
            tracing::info!(
                "the payload falls through the autopilot's wind, {} (the scenario's was {})",
                show(air.mean_ned_m_s),
                show(scenario)
            );
            // A steady autopilot wind has no gusts; a turbulent one keeps the scenario's.
            let gust_sigma_m_s = match air.turbulence > 0.0 {
                true => scene.wind().gust_sigma_m_s,
                false => 0.0,
            };
            scene.set_wind(WindModel {
                mean_ned_m_s: air.mean_ned_m_s,
                gust_sigma_m_s,
                ..*scene.wind()
            });
            Ok(())
        }
        (Verdict::Simulated(air), WindSource::Scenario) => {
            let off = (air.mean_ned_m_s - scenario).norm();
            match off <= WIND_TOLERANCE_M_S {
                true => Ok(()),
                false => Err(unfollowable(format!(
                    "the autopilot's vehicle flies in {} of wind (SIM_WIND_SPD, SIM_WIND_DIR), \
                     the scenario's payload would fall through {}: set the autopilot's wind to \
                     the scenario's, or wind = \"autopilot\" under [external]",
                    show(air.mean_ned_m_s),
                    show(scenario)
                ))),
            }
        }
    }
}

/// The autopilot is set up so that the world cannot follow it: a restart would not change
/// that, so it is a configuration error (the supervisor gives up and says why).
fn unfollowable(why: String) -> RunError {
    RunError::Config(ConfigError::unusable(why))
}

/// The truth at the scene's time, when it is due and the vehicle is known then.
fn publish_truth<P: Publisher<SimTruth>>(
    scene: &Scene,
    follower: &Follower,
    cadence: &mut Cadence,
    stamp: &impl Fn(f64) -> u64,
    outbox: &mut Outbox<P, SimTruth>,
) -> Result<(), RunError> {
    let t = scene.time_s();
    if !cadence.due(t) {
        return Ok(());
    }
    let at = stamp(t);
    let track = follower.track();
    if let (Some(state), Some((gimbal, roll))) = (track.state_at(at), track.gimbal_at(at)) {
        let truth = scene.truth(state.vehicle(), gimbal, roll);
        outbox.publish(at, truth_message(&truth, stamp))?;
    }
    Ok(())
}
