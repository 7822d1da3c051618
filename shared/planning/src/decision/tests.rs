use ed25519_dalek::SigningKey;
use trackdrop_authorization::{sign_authorization, OperatorKey};
use trackdrop_ballistics::closed_form::state_at;

use trackdrop_messages::{BoundedVec, Name, OperatorCommand, ServiceHealth};

use super::*;

const UNIX_MS: u64 = 1_000_000;

fn operator() -> (SigningKey, OperatorKey) {
    let signing = SigningKey::from_bytes(&[7u8; 32]);
    let key = OperatorKey::of(1, &signing);
    (signing, key)
}

fn signed(
    key: &SigningKey,
    vehicle: &str,
    track: u32,
    nonce: u64,
    expires: u64,
) -> OperatorCommand {
    sign_authorization(key, 1, vehicle, track, nonce, expires)
}

/// A target moving north at 2 m/s from the origin, a UAV behind it at 20 m flying north at
/// 6 m/s: straight lines, so the release time has one right answer; or the target speeding
/// up (or braking) at `accel_m_s2`.
struct Scene {
    t: f64,
    accel_m_s2: f64,
}

impl Scene {
    fn now_ns(&self) -> u64 {
        ((self.t + 10.0) * 1e9) as u64
    }

    /// What the planner is given at the scene's time.
    fn inputs<'a>(
        &self,
        track: Option<&'a Track>,
        uav: Option<&'a UavState>,
        health: Option<&'a Health>,
        vehicle: Option<&'a VehicleStatus>,
    ) -> Inputs<'a> {
        Inputs {
            now_ns: self.now_ns(),
            now_unix_ms: UNIX_MS,
            track,
            uav,
            health,
            vehicle,
        }
    }

    fn track(&self) -> Track {
        Track {
            id: 7,
            status: TrackStatus::Confirmed,
            position_ned_m: [
                2.0 * self.t + 0.5 * self.accel_m_s2 * self.t * self.t,
                0.0,
                0.0,
            ],
            velocity_ned_m_s: [2.0, 0.0, 0.0],
            position_cov_m2: [0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.01],
            velocity_cov_m2_s2: [0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.01],
            last_update_ns: self.now_ns(),
            ..Default::default()
        }
    }

    fn uav(&self) -> UavState {
        let mut u = UavState {
            position_ned_m: [-30.0 + 6.0 * self.t, 0.0, -20.0],
            velocity_ned_m_s: [6.0, 0.0, 0.0],
            ned_from_body_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        u.header.stamp_ns = self.now_ns();
        u
    }
}

/// Runs the scene at 20 Hz for `seconds`; returns the plans and the release with its time.
fn fly(
    planner: &mut Planner,
    authorizer: &Authorizer,
    seconds: f64,
    health: Option<&Health>,
) -> (Vec<ReleasePlan>, Vec<(f64, ReleaseCommand)>) {
    fly_over(planner, authorizer, seconds, health, 0.0, SEEN_BEFORE_S)
}

/// The scenes' track is seen from this long before their start (54 m behind it), so that it
/// is old enough to release on (`min_release_track_age_s`) when the gap closes.
const SEEN_BEFORE_S: f64 = 4.0;

/// The scene, its target accelerating at `accel_m_s2`, its track first seen `seen_before_s`
/// before its start.
fn fly_over(
    planner: &mut Planner,
    authorizer: &Authorizer,
    seconds: f64,
    health: Option<&Health>,
    accel_m_s2: f64,
    seen_before_s: f64,
) -> (Vec<ReleasePlan>, Vec<(f64, ReleaseCommand)>) {
    let mut scene = Scene {
        t: -seen_before_s,
        accel_m_s2,
    };
    let (mut plans, mut releases) = (Vec::new(), Vec::new());
    while scene.t < seconds {
        let (track, uav) = (scene.track(), scene.uav());
        let d = planner.step(
            &scene.inputs(Some(&track), Some(&uav), health, None),
            authorizer,
        );
        plans.push(d.plan);
        if let Some(r) = d.release {
            releases.push((scene.t, r));
        }
        scene.t += 0.05;
    }
    (plans, releases)
}

/// The scene from `SEEN_BEFORE_S` before its start, authorized, until the planner releases
/// (within 15 s, or `None`): each step's UAV state through `alter` (given the scene's time)
/// and each decision through `check` (given that state).
fn until_release(
    planner: &mut Planner,
    mut alter: impl FnMut(f64, &mut UavState),
    mut check: impl FnMut(&UavState, &Decision),
) -> Option<Decision> {
    let authorizer = authorized();
    let mut scene = Scene {
        t: -SEEN_BEFORE_S,
        accel_m_s2: 0.0,
    };
    while scene.t < 15.0 {
        let (track, mut uav) = (scene.track(), scene.uav());
        alter(scene.t, &mut uav);
        let d = planner.step(
            &scene.inputs(Some(&track), Some(&uav), None, None),
            &authorizer,
        );
        check(&uav, &d);
        if d.release.is_some() {
            return Some(d);
        }
        scene.t += 0.05;
    }
    None
}

fn guide(planner: &mut Planner, fit: &crate::target_fit::Fit, uav: &UavState) -> GuidanceSetpoint {
    let drift = planner.wind_drift(uav, uav.velocity_ned_m_s.into());
    approach(&planner.config, &mut planner.repositioning, fit, uav, drift)
}

/// What the approach flies from `uav` at a target moving straight along north: straight at
/// where the target will be when a payload let go after closing the gap at 4 m/s lands,
/// `gap / 4 + 0.05` s from now (the release latency), upwind of it by `drift`.
fn straight_at_the_impact(
    fit: &crate::target_fit::Fit,
    uav: &UavState,
    drift: Vector2<f64>,
) -> Vector2<f64> {
    let to_target = (fit.position_ned_m - Vector3::from(uav.position_ned_m)).xy();
    let to_impact_s = to_target.x / 4.0 + 0.05;
    fit.velocity_ned_m_s.xy() + (to_target - drift) / to_impact_s
}

/// The scene's target as the planner's line fit would have it.
fn fit(scene: &Scene) -> crate::target_fit::Fit {
    let t = scene.track();
    crate::target_fit::Fit {
        position_ned_m: t.position_ned_m.into(),
        velocity_ned_m_s: t.velocity_ned_m_s.into(),
        position_cov_m2: nalgebra::Matrix3::zeros(),
        velocity_cov_m2_s2: nalgebra::Matrix3::zeros(),
        acceleration_ned_m_s2: nalgebra::Vector3::zeros(),
        turn: crate::turn::TurnRate::NONE,
        turn_lever: Default::default(),
        span_s: 3.0,
        age_s: 10.0,
    }
}

fn authorized() -> Authorizer {
    let (signing, key) = operator();
    let mut a = Authorizer::new("uav1", &[key]).unwrap();
    a.apply(&signed(&signing, "uav1", 7, 1, UNIX_MS + 60_000), UNIX_MS)
        .unwrap();
    a
}

#[test]
fn authorized_it_releases_once_and_the_payload_lands_on_the_target() {
    let config = PlannerConfig::default();
    let env = Environment::new(config.drag, Vector3::zeros());
    let mut planner = Planner::new(config.clone());
    let (plans, releases) = fly(&mut planner, &authorized(), 15.0, None);
    assert_eq!(releases.len(), 1, "exactly one release");
    let (t, release) = releases[0];
    assert_eq!((release.track_id, release.authorization_nonce), (7, 1));
    assert!(plans.iter().any(|p| p.state == PlannerState::Armed));
    assert_eq!(plans.last().unwrap().state, PlannerState::Released);
    // Independent check with the closed form of eq 1: where does a payload let go at
    // t + latency from the UAV land, and where is the target then?
    let leaves = t + config.release_latency_s;
    let start = PayloadState {
        position_ned_m: Vector3::new(-30.0 + 6.0 * leaves, 0.0, -20.0),
        velocity_ned_m_s: Vector3::new(6.0, 0.0, 0.0),
    };
    let (mut lo, mut hi) = (0.0, 5.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if state_at(&env, &start, mid).unwrap().position_ned_m.z < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let impact = state_at(&env, &start, hi).unwrap().position_ned_m;
    let target = 2.0 * (leaves + hi);
    let miss = (impact.x - target).hypot(impact.y);
    // Released within 25 ms of the ideal time at a closing speed of 4 m/s: 0.1 m.
    assert!(miss < 0.15, "lands {miss} m from the target");
}

#[test]
fn a_target_that_brakes_is_refused_for_the_dispersion_its_deceleration_adds() {
    // Braking at 1 m/s^2: the straight line through the last 3 s misses the target's place
    // at the impact by up to a t^2 / 2 ~ 2.3 m; the fitted acceleration says so and the gate
    // refuses.
    let mut planner = Planner::new(PlannerConfig::default());
    let (plans, releases) = fly_over(&mut planner, &authorized(), 15.0, None, -1.0, SEEN_BEFORE_S);
    assert!(releases.is_empty(), "released at {:?}", releases[0].0);
    let mut seen: Vec<RefusalReason> = plans.iter().map(|p| p.refusal).collect();
    seen.dedup();
    assert!(
        seen.contains(&RefusalReason::DispersionTooLarge),
        "{seen:?}"
    );
    // 0.01 m/s^2 is noise to the gate: the release goes.
    let mut planner = Planner::new(PlannerConfig::default());
    let (_, releases) = fly_over(&mut planner, &authorized(), 15.0, None, 0.01, SEEN_BEFORE_S);
    assert_eq!(releases.len(), 1);
}

#[test]
fn the_predicted_scatter_holds_what_the_positions_wander_does_to_the_line() {
    // The scene's straight lines are exact, so with every other sigma zero the prediction is
    // the wander's alone: circular, of the sigma the line carries it with from its samples
    // (3 s at 20 Hz, the newest now) to the impact ~2.1 s on, and the Rayleigh median of it.
    let wander = Wander {
        sigma_m: 0.3,
        time_constant_s: 60.0,
    };
    let config = PlannerConfig {
        height_sigma_m: 0.0,
        drag_sigma_fraction: 0.0,
        wind_sigma_m_s: 0.0,
        latency_sigma_s: 0.0,
        position_wander: wander,
        dispersion_samples: 4000,
        ..PlannerConfig::default()
    };
    let release = until_release(&mut Planner::new(config), |_, _| {}, |_, _| {});
    let predicted = release.expect("no release").predicted.unwrap();
    let ts: Vec<f64> = (0..=60).map(|k| k as f64 * 0.05).collect();
    let sigma = |ahead: f64| wander.line_sigma_m(&ts, 3.0 + ahead, 3.0);
    let rayleigh = (2.0 * 2f64.ln()).sqrt();
    let (low, high) = (0.95 * sigma(2.0) * rayleigh, 1.05 * sigma(2.2) * rayleigh);
    assert!(
        (low..high).contains(&predicted.cep50_m),
        "{} not in {low}..{high}",
        predicted.cep50_m
    );
}

#[test]
fn one_state_with_no_position_does_not_keep_the_release_from_coming() {
    // A NaN position from the autopilot, once, 1 s into the track: refused for that step as no
    // state, and no NaN guidance; the turn fit's window, which keeps its samples 10 s, past the
    // release, is not given it.
    let release = until_release(
        &mut Planner::new(PlannerConfig::default()),
        |t, uav| {
            if (t + 3.0).abs() < 0.01 {
                uav.position_ned_m = [f64::NAN; 3];
            }
        },
        |uav, d| {
            if uav.position_ned_m[0].is_nan() {
                assert_eq!(d.plan.refusal, RefusalReason::AutopilotLinkLost);
                assert!(d.guidance.is_none());
            }
        },
    );
    assert!(release.is_some());
}

#[test]
fn a_track_younger_than_the_release_age_is_not_released_on() {
    // Seen first at the scene's start, the track is 5.6 s old when the gap closes to the throw.
    let (plans, releases) = fly_over(
        &mut Planner::new(PlannerConfig::default()),
        &authorized(),
        15.0,
        None,
        0.0,
        0.0,
    );
    assert!(releases.is_empty(), "released at {:?}", releases[0].0);
    assert!(plans
        .iter()
        .any(|p| p.state == PlannerState::Refused && p.refusal == RefusalReason::TrackStale));
    let young = PlannerConfig {
        min_release_track_age_s: 5.0,
        ..Default::default()
    };
    let (_, releases) = fly_over(
        &mut Planner::new(young),
        &authorized(),
        15.0,
        None,
        0.0,
        0.0,
    );
    assert_eq!(releases.len(), 1);
}

#[test]
fn a_release_planned_to_miss_by_more_than_the_hit_radius_is_not_made() {
    // The scene's UAV flies the target's line whatever it is told, so a crosswind the planner
    // knows of carries the payload off it by the drift: 0.098 s x the wind at 20 m (linear
    // drag's closed form), 0.39 m in 4 m/s, beyond the 0.35 m hit radius; 0.20 m in 2 m/s.
    let released = |wind_m_s: f64| {
        let mut planner = Planner::new(PlannerConfig {
            wind_ned_m_s: [0.0, wind_m_s, 0.0],
            ..Default::default()
        });
        let (plans, releases) = fly(&mut planner, &authorized(), 15.0, None);
        // A plan says where it lands only with a release point in reach.
        for p in &plans {
            let in_reach = p.predicted_miss_m <= 0.35;
            assert_eq!(p.predicted_impact_ned_m[0].is_finite(), in_reach, "{p:?}");
        }
        let closest = plans
            .iter()
            .map(|p| p.predicted_miss_m)
            .filter(|m| m.is_finite())
            .fold(f64::INFINITY, f64::min);
        (releases.len(), closest)
    };
    let (count, closest) = released(4.0);
    assert_eq!(count, 0);
    assert!((closest - 0.39).abs() < 0.02, "{closest}");
    let (count, closest) = released(2.0);
    assert_eq!(count, 1);
    assert!((closest - 0.20).abs() < 0.02, "{closest}");
}

#[test]
fn without_authorization_it_refuses_and_says_so() {
    let (_, key) = operator();
    let unauthorized = Authorizer::new("uav1", &[key]).unwrap();
    let mut planner = Planner::new(PlannerConfig::default());
    let (plans, releases) = fly(&mut planner, &unauthorized, 15.0, None);
    assert!(releases.is_empty());
    assert!(plans
        .iter()
        .any(|p| p.state == PlannerState::Refused && p.refusal == RefusalReason::NotAuthorized));
}

fn refusals(config: PlannerConfig, health: Option<&Health>) -> Vec<RefusalReason> {
    let mut planner = Planner::new(config);
    let (plans, releases) = fly(&mut planner, &authorized(), 15.0, health);
    assert!(releases.is_empty());
    plans
        .iter()
        .map(|p| p.refusal)
        .filter(|r| *r != RefusalReason::None)
        .collect()
}

#[test]
fn every_part_of_the_envelope_can_refuse() {
    let geofence = PlannerConfig {
        geofence_ned_m: vec![
            [-100.0, -100.0],
            [0.0, -100.0],
            [0.0, 100.0],
            [-100.0, 100.0],
        ],
        ..Default::default()
    };
    assert!(refusals(geofence, None).contains(&RefusalReason::ImpactOutsideGeofence));
    let height = PlannerConfig {
        height_window_m: [25.0, 40.0],
        ..Default::default()
    };
    assert!(refusals(height, None).contains(&RefusalReason::HeightOutsideWindow));
    let speed = PlannerConfig {
        speed_window_m_s: [0.0, 5.0],
        ..Default::default()
    };
    assert!(refusals(speed, None).contains(&RefusalReason::SpeedOutsideWindow));
    let tight = PlannerConfig {
        max_r95_m: 0.01,
        ..Default::default()
    };
    assert!(refusals(tight, None).contains(&RefusalReason::DispersionTooLarge));
    let needs = PlannerConfig {
        required_services: vec!["fusion".into()],
        ..Default::default()
    };
    assert!(refusals(needs.clone(), None).contains(&RefusalReason::UpstreamUnhealthy));
    let mut services = BoundedVec::default();
    services
        .push(ServiceHealth {
            name: Name::new("fusion").unwrap(),
            state: SupervisedState::Running,
            reported: ServiceState::Degraded,
            ..Default::default()
        })
        .unwrap();
    let mut degraded = Health {
        services,
        ..Default::default()
    };
    degraded.header.stamp_ns = 1_000_000_000;
    // A stale health message counts as unhealthy too, so this covers both.
    assert!(refusals(needs, Some(&degraded)).contains(&RefusalReason::UpstreamUnhealthy));
}

#[test]
fn stale_inputs_are_refusals_not_guesses() {
    let mut planner = Planner::new(PlannerConfig::default());
    let scene = Scene {
        t: 1.0,
        accel_m_s2: 0.0,
    };
    let (mut track, uav) = (scene.track(), scene.uav());
    let auth = authorized();
    let step = |p: &mut Planner, track: Option<&Track>, uav: Option<&UavState>| {
        p.step(&scene.inputs(track, uav, None, None), &auth)
    };
    let d = step(&mut planner, Some(&track), None);
    assert_eq!(d.plan.refusal, RefusalReason::AutopilotLinkLost);
    assert!(d.guidance.is_none(), "no state: no guidance");
    assert_eq!(
        step(&mut planner, None, Some(&uav)).plan.refusal,
        RefusalReason::NoConfirmedTrack
    );
    track.last_update_ns -= 500_000_000;
    assert_eq!(
        step(&mut planner, Some(&track), Some(&uav)).plan.refusal,
        RefusalReason::TrackStale
    );
    track.status = TrackStatus::Tentative;
    assert_eq!(
        step(&mut planner, Some(&track), Some(&uav)).plan.refusal,
        RefusalReason::NoConfirmedTrack
    );
}

#[test]
fn the_approach_comes_onto_the_targets_line_behind_it() {
    let mut planner = Planner::new(PlannerConfig::default());
    let scene = Scene {
        t: 0.0,
        accel_m_s2: 0.0,
    };
    let mut uav = scene.uav();
    uav.position_ned_m = [-30.0, 8.0, -12.0];
    let g = guide(&mut planner, &fit(&scene), &uav);
    // Target speed 2 + closing 4 along north (a little less: the latency's 0.05 s is in the
    // time to the impact), back toward the line (east -8 m), and down to 20 m.
    let aimed = straight_at_the_impact(&fit(&scene), &uav, Vector2::zeros());
    let flown = Vector2::new(g.velocity_ned_m_s[0], g.velocity_ned_m_s[1]);
    assert!((flown - aimed).norm() < 1e-9, "{flown} {aimed}");
    assert!((5.9..6.0).contains(&flown.x) && flown.y < -0.9, "{flown}");
    assert!(
        g.velocity_ned_m_s[2] < 0.0,
        "climb (negative down) from 12 m to 20 m"
    );
    assert!(
        g.yaw_rad.is_nan(),
        "the nose stays: turning it could outrun the gimbal"
    );
}

#[test]
fn past_the_target_it_falls_back_for_another_pass() {
    let mut planner = Planner::new(PlannerConfig::default());
    let scene = Scene {
        t: 0.0,
        accel_m_s2: 0.0,
    };
    let mut uav = scene.uav();
    uav.position_ned_m = [5.0, 0.0, -20.0];
    let g = guide(&mut planner, &fit(&scene), &uav);
    assert!(
        (g.velocity_ned_m_s[0] - (2.0 - 4.0)).abs() < 1e-9,
        "{:?}",
        g.velocity_ned_m_s
    );
    // Still falling back when somewhat behind again (the throw is 4 m/s x 2.02 s = 8 m, and
    // 10 m more), approaching once far enough.
    uav.position_ned_m = [-12.0, 0.0, -20.0];
    assert!(guide(&mut planner, &fit(&scene), &uav).velocity_ned_m_s[0] < 0.0);
    uav.position_ned_m = [-30.0, 0.0, -20.0];
    let aimed = straight_at_the_impact(&fit(&scene), &uav, Vector2::zeros());
    assert!((guide(&mut planner, &fit(&scene), &uav).velocity_ned_m_s[0] - aimed.x).abs() < 1e-9);
}

/// The planner flying the simulator's vehicle (its dynamics, lags and limits) onto the
/// drop-20m target from the true track, released through the simulated gripper, in the
/// scenario's wind or in `wind_ned_m_s`, its target or `target`; the miss.
fn closed_loop_miss(
    wind_ned_m_s: Option<Vector3<f64>>,
    target: Option<trackdrop_sim::target::TargetMotion>,
) -> f64 {
    use trackdrop_sim::autopilot::{Autopilot, FlightMode};
    use trackdrop_sim::scenario::Scenario;
    use trackdrop_sim::vehicle::Setpoint;
    use trackdrop_sim::world::World;

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios/drop-20m.toml");
    let mut s = Scenario::load(&path).unwrap();
    if let Some(wind) = wind_ned_m_s {
        s.world.wind.mean_ned_m_s = wind;
    }
    if let Some(motion) = target {
        s.world.target.motion = motion;
    }
    let mut world = World::new(s.world.clone(), s.seed);
    let mut autopilot = Autopilot::new(true);
    let config = PlannerConfig {
        wind_ned_m_s: s.world.wind.mean_ned_m_s.into(),
        ..Default::default()
    };
    let mut planner = Planner::new(config);
    let auth = authorized();
    let steps_per_plan = (0.05 / s.step_s).round() as usize;
    let mut k = 0usize;
    while world.payload().impact().is_none() && world.time_s() < 40.0 {
        if k % steps_per_plan == 0 {
            let truth = world.truth();
            let now_ns = (world.time_s() * 1e9) as u64 + 1;
            let track = Track {
                id: 7,
                status: TrackStatus::Confirmed,
                position_ned_m: truth.target_ned_m.into(),
                velocity_ned_m_s: truth.target_velocity_ned_m_s.into(),
                last_update_ns: now_ns,
                ..Default::default()
            };
            let mut uav = UavState {
                position_ned_m: truth.vehicle.position_ned_m.into(),
                velocity_ned_m_s: truth.vehicle.velocity_ned_m_s.into(),
                ..Default::default()
            };
            uav.header.stamp_ns = now_ns;
            let d = planner.step(
                &Inputs {
                    now_ns,
                    now_unix_ms: UNIX_MS,
                    track: Some(&track),
                    uav: Some(&uav),
                    health: None,
                    vehicle: None,
                },
                &auth,
            );
            if let Some(g) = d.guidance {
                if autopilot.mode() != FlightMode::Guided {
                    autopilot.set_mode(FlightMode::Guided, &world);
                }
                autopilot
                    .guide(
                        Setpoint::Velocity {
                            velocity_ned_m_s: g.velocity_ned_m_s.into(),
                            yaw_rad: g.yaw_rad.is_finite().then_some(g.yaw_rad),
                        },
                        &world,
                    )
                    .unwrap();
            }
            if d.release.is_some() {
                autopilot.release(&mut world).unwrap();
            }
        }
        let commands = autopilot.commands(&world, &s.mission, &s.gimbal_script);
        world.step(s.step_s, &commands);
        k += 1;
    }
    world
        .payload()
        .impact()
        .expect("released and landed")
        .miss_m
}

#[test]
fn in_closed_loop_with_the_simulated_vehicle_the_drop_lands_on_the_target() {
    // Perfect knowledge but for the gusts and the 25 ms decision step: the oracle's 0.06 m CEP50.
    let miss_m = closed_loop_miss(None, None);
    assert!(miss_m < 0.4, "{miss_m}");
}

#[test]
fn on_a_slow_turn_it_flies_at_where_the_target_will_be_and_lands_on_it() {
    // The envelope's slow turn: 1 m/s on a 20 m circle, from 40 m behind. Flown along the
    // turn, the vehicle's sideways velocity (rate x throw, 0.5 m/s) carried its payloads 1 m
    // outside the turn, and no release came within the hit radius.
    let miss_m = closed_loop_miss(
        None,
        Some(trackdrop_sim::target::TargetMotion::Turning {
            start_ned_m: Vector3::zeros(),
            radius_m: 20.0,
            speed_m_s: 1.0,
        }),
    );
    assert!(miss_m < 0.3, "{miss_m}");
}

#[test]
fn in_a_crosswind_it_flies_upwind_of_the_targets_line_by_the_drift() {
    // 6 m/s across the track carries this payload 0.6 m over its 2 s fall: flown on the
    // target's line, that is the miss.
    let miss_m = closed_loop_miss(Some(Vector3::new(0.0, 6.0, 0.0)), None);
    assert!(miss_m < 0.3, "{miss_m}");
}

#[test]
fn the_drift_it_aims_off_by_is_linear_drags_closed_form() {
    let k = 0.05;
    let planner = Planner::new(PlannerConfig {
        drag: Drag::Linear { k_per_s: k },
        wind_ned_m_s: [0.0, 6.0, 0.0],
        ..Default::default()
    });
    let uav = Scene {
        t: 0.0,
        accel_m_s2: 0.0,
    }
    .uav();
    let drift = planner.wind_drift(&uav, uav.velocity_ned_m_s.into());
    // Linear drag leaves the vertical fall as it is, so its time is the still air's; across,
    // x(t) = w (t - (1 - e^-kt) / k) from rest relative to the ground.
    let still = Environment::new(Drag::Linear { k_per_s: k }, Vector3::zeros());
    let release = PayloadState {
        position_ned_m: Vector3::new(0.0, 0.0, -20.0),
        velocity_ned_m_s: Vector3::new(6.0, 0.0, 0.0),
    };
    let t = impact(&still, &release, 0.0).unwrap().fall_time_s;
    let expected = 6.0 * (t - (1.0 - (-k * t).exp()) / k);
    assert!((drift.y - expected).abs() < 1e-6, "{drift:?} {expected}");
    assert!(drift.x.abs() < 1e-6);
    // Its lateral guidance: upwind, west, from on the line, toward the point that far upwind
    // of the target's.
    let target = fit(&Scene {
        t: 0.0,
        accel_m_s2: 0.0,
    });
    let g = guide(&mut Planner::new(planner.config.clone()), &target, &uav);
    let aimed = straight_at_the_impact(&target, &uav, drift);
    assert!(aimed.y < -0.05, "{aimed}");
    assert!(
        (g.velocity_ned_m_s[1] - aimed.y).abs() < 1e-9,
        "{:?}",
        g.velocity_ned_m_s
    );
}

#[test]
fn a_pilot_override_stops_guidance_and_release_until_the_operator_authorizes_again() {
    let (signing, key) = operator();
    let mut authorizer = Authorizer::new("uav1", &[key]).unwrap();
    authorizer
        .apply(&signed(&signing, "uav1", 7, 1, UNIX_MS + 60_000), UNIX_MS)
        .unwrap();
    let mut planner = Planner::new(PlannerConfig::default());
    let mut vehicle = VehicleStatus::default();
    let mut scene = Scene {
        t: 0.0,
        accel_m_s2: 0.0,
    };
    let mut step = |planner: &mut Planner, authorizer: &Authorizer, vehicle: &VehicleStatus| {
        let (track, uav) = (scene.track(), scene.uav());
        let d = planner.step(
            &scene.inputs(Some(&track), Some(&uav), None, Some(vehicle)),
            authorizer,
        );
        scene.t += 0.05;
        d
    };
    // Approaching, authorized, guiding once the track is old enough to steer by.
    let guided = (0..40)
        .map(|_| step(&mut planner, &authorizer, &vehicle))
        .last()
        .unwrap();
    assert!(guided.guidance.is_some() && guided.release.is_none());
    // The safety pilot switches to LOITER: no guidance, no release, and it says why, for as
    // long as the operator does not authorize again (well past the release time).
    vehicle.pilot_override_ns = 1_500_000_000;
    for _ in 0..300 {
        let d = step(&mut planner, &authorizer, &vehicle);
        assert!(d.guidance.is_none() && d.release.is_none());
        assert_eq!(
            (d.plan.state, d.plan.refusal),
            (PlannerState::Refused, RefusalReason::PilotOverride)
        );
    }
    // A new authorization is the operator deciding again: guidance resumes once the target's
    // fit has its samples again.
    authorizer
        .apply(&signed(&signing, "uav1", 7, 2, UNIX_MS + 60_000), UNIX_MS)
        .unwrap();
    let resumed: Vec<Decision> = (0..40)
        .map(|_| step(&mut planner, &authorizer, &vehicle))
        .collect();
    assert!(resumed
        .iter()
        .all(|d| d.plan.refusal != RefusalReason::PilotOverride));
    assert!(resumed.last().unwrap().guidance.is_some());
    // The same override seen again is not a new one; a later one is.
    assert!(step(&mut planner, &authorizer, &vehicle).guidance.is_some());
    vehicle.pilot_override_ns += 1;
    assert_eq!(
        step(&mut planner, &authorizer, &vehicle).plan.refusal,
        RefusalReason::PilotOverride
    );
}
