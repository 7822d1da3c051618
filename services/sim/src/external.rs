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
    let mut camera = CameraOut::new(node, scenario)?;
    let mut truth = node.outbox(topics::SIM_TRUTH)?;
    let mut scene = Scene::new(&scenario.world);
    let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
    rng.set_stream(1);
    let mut header = MavHeader {
        system_id: 1,
        component_id: WORLD_COMPONENT,
        sequence: 0,
    };
    let truth_period = 1.0 / config.truth_rate_hz;
    let mut next_truth_s = 0.0;
    let mut exposure: Option<Exposure> = None;
    let mut release: Option<TrueState> = None;
    let mut unrendered = 0u64;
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
            match event {
                Event::Origin(origin) => {
                    tracing::info!(
                        latitude_deg = origin.latitude_deg,
                        longitude_deg = origin.longitude_deg,
                        altitude_m = origin.altitude_m,
                        "the scene is placed at the autopilot's EKF origin"
                    );
                    check_scenario_home(&scenario.autopilot.home, &origin);
                }
                Event::Air(verdict) => adopt_air(verdict, external.wind, &mut scene)?,
                Event::Released(state) => {
                    tracing::info!(
                        height_m = -state.position_ned_m.z,
                        speed_m_s = state.velocity_ned_m_s.norm(),
                        "the gripper opened: the payload falls"
                    );
                    release = Some(state);
                }
                Event::Notice(text) => tracing::warn!("{text}"),
            }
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
        let t_of = |ns: u64| ns.saturating_sub(zero) as f64 * 1e-9;
        let stamp = |t_s: f64| zero + (t_s * 1e9) as u64;
        let t_now = t_of(now);
        if exposure.is_none() {
            exposure = camera.exposure_due(t_now);
        }
        // The scene goes up to now, stopping at the release and at the exposure.
        loop {
            let mut until = t_now;
            if let Some(e) = exposure {
                until = until.min(e.t_s);
            }
            if let Some(r) = release {
                until = until.min(t_of(r.t_ns));
            }
            scene.advance_to(until, scenario.step_s, &mut rng);
            publish_truth(
                &scene,
                &follower,
                &mut next_truth_s,
                truth_period,
                &stamp,
                &mut truth,
            )?;
            if let Some(r) = release.filter(|r| t_of(r.t_ns) <= scene.time_s() + 1e-9) {
                scene.release(t_of(r.t_ns), r.position_ned_m, r.velocity_ned_m_s);
                release = None;
                continue;
            }
            let Some(e) = exposure.filter(|e| e.t_s <= scene.time_s() + 1e-9) else {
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
                Some(pose) => camera.take(e, &scene, &pose)?,
                None => unrendered += 1,
            }
            exposure = None;
        }
        camera.publish_due(t_now, node, stamp)?;

        match follower.waiting_for(now) {
            Some(why) => node.degrade(&why)?,
            None => node.set_state(ServiceState::Running)?,
        }
        node.keep_alive()?;
        std::thread::sleep(node.until_next_beat().min(Duration::from_millis(2)));
    }
    let summary = SimSummary {
        sim_time_s: scene.time_s(),
        frames: camera.sent(),
        miss_m: scene.payload().impact().map(|i| i.miss_m),
    };
    tracing::info!(
        sim_time_s = summary.sim_time_s,
        frames = summary.frames,
        unrendered,
        miss_m = ?summary.miss_m,
        mavlink_garbage = link.garbage.load(std::sync::atomic::Ordering::Relaxed),
        "following done"
    );
    Ok(summary)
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
    RunError::Config(ConfigError::Invalid {
        path: None,
        message: why,
    })
}

/// The truth at the scene's time, when it is due and the vehicle is known then.
fn publish_truth<P: Publisher<SimTruth>>(
    scene: &Scene,
    follower: &Follower,
    next_truth_s: &mut f64,
    period_s: f64,
    stamp: &impl Fn(f64) -> u64,
    outbox: &mut Outbox<P, SimTruth>,
) -> Result<(), RunError> {
    let t = scene.time_s();
    if t + 1e-9 < *next_truth_s {
        return Ok(());
    }
    // After a jump, one period on from now: never twice for one instant.
    *next_truth_s = (*next_truth_s + period_s).max(t + period_s);
    let at = stamp(t);
    let track = follower.track();
    if let (Some(state), Some((gimbal, roll))) = (track.state_at(at), track.gimbal_at(at)) {
        let truth = scene.truth(state.vehicle(), gimbal, roll);
        outbox.publish(at, truth_message(&truth, stamp))?;
    }
    Ok(())
}
