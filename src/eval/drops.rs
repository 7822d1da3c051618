//! `trackdrop eval drops`: Monte Carlo of whole engagements, in-process and as fast as the CPU
//! allows, with the library code the services run: the sensing half (`sensing.rs`: world,
//! rendered camera, colour detector, geolocator), the fusion tracker, the gimbal's damped
//! Jacobian and the planner with its envelope and authorization.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use ed25519_dalek::SigningKey;
use nalgebra::Vector3;
use trackdrop_authorization::{sign_authorization, Authorizer, OperatorKey};
use trackdrop_ballistics::dispersion::Dispersion;
use trackdrop_control::Rates;
use trackdrop_fusion::tracker::{Tracker, TrackerConfig};
use trackdrop_fusion::FilterSpec;
use trackdrop_mavlink::engagement::{Engagement, EngagementConfig};
use trackdrop_mavlink::profile::Autopilot as AutopilotProfile;
use trackdrop_mavlink::state::heading_rad;
use trackdrop_mavlink::Target;
use trackdrop_messages::{
    GuidanceSetpoint, Observation, RefusalReason, Track, TrackStatus, Tracks,
};
use trackdrop_planning::decision::{Inputs, Planner, PlannerConfig};
use trackdrop_pointing::{Pointing, PointingConfig};
use trackdrop_sim::autopilot::{Autopilot, FlightMode, GimbalTarget};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::vehicle::Setpoint;
use trackdrop_sim::world::World;

use super::plot::{line_chart, Series};
use super::sensing::{ns, Sensing};

/// How one engagement ended.
enum Ending {
    Landed {
        miss_m: f64,
        offset: Vector3<f64>,
    },
    /// No release before the time ran out; the planner's last refusal.
    NoRelease(RefusalReason),
}

const VEHICLE: &str = "eval";
/// The simulator's autopilot, whose conventions the bridge would apply.
const ARDUCOPTER: AutopilotProfile = AutopilotProfile::ArduCopter;
const UNIX_MS: u64 = 1_700_000_000_000;

/// The observations into the tracker as the fusion service takes them; its tracks after the
/// last, if there was one.
fn fuse(
    tracker: &mut Tracker,
    observations: &[Observation],
    now: u64,
    taken: &mut u64,
) -> Option<Tracks> {
    let mut tracks = None;
    for o in observations {
        tracker.observe(&trackdrop_fusion::messages::observation(o));
        *taken += 1;
        tracker.maintain(now);
        tracks = Some(trackdrop_fusion::messages::tracks_message(
            tracker, now, *taken,
        ));
    }
    tracks
}

/// The operator at the ground station, who authorizes the confirmed primary track, and a new
/// one if the target is re-acquired under another id (as `trackdrop authorize --follow`).
struct Operator {
    key: SigningKey,
    authorized: Option<u32>,
    nonce: u64,
}

impl Operator {
    fn follow(
        &mut self,
        primary: Option<&Track>,
        authorizer: &mut Authorizer,
    ) -> anyhow::Result<()> {
        if let Some(p) = primary.filter(|p| p.status == TrackStatus::Confirmed) {
            if self.authorized != Some(p.id) {
                self.nonce += 1;
                let expires = UNIX_MS + 3_600_000;
                let command = sign_authorization(&self.key, 1, VEHICLE, p.id, self.nonce, expires);
                authorizer.apply(&command, UNIX_MS)?;
                self.authorized = Some(p.id);
            }
        }
        Ok(())
    }
}

/// The planner's guidance as the bridge flies it: GUIDED asked for, the heading held unless
/// the planner gives one.
fn fly(
    guidance: &GuidanceSetpoint,
    heading_rad: Option<f64>,
    now: u64,
    engagement: &mut Engagement,
    autopilot: &mut Autopilot,
    world: &World,
) {
    if let Ok(steering) = engagement.steer(guidance, heading_rad, Some(ARDUCOPTER), now) {
        if steering.mode_request.is_some() {
            autopilot.set_mode(FlightMode::Guided, world);
        }
        let s = steering.setpoint;
        let setpoint = Setpoint::Velocity {
            velocity_ned_m_s: s.velocity_ned_m_s.into(),
            yaw_rad: s.yaw_rad.is_finite().then_some(s.yaw_rad),
        };
        // Refused only outside GUIDED, which was just set.
        let _ = autopilot.guide(setpoint, world);
    }
}

fn engagement(scenario: &Scenario, seed: u64, limit_s: f64) -> anyhow::Result<Ending> {
    let scenario = Scenario {
        seed,
        ..scenario.clone()
    };
    let s = &scenario;
    let mut world = World::new(s.world.clone(), seed);
    let mut autopilot = Autopilot::new(s.airborne_at_start());
    let mut sensing = Sensing::new(s)?;
    let mut tracker = Tracker::new(
        TrackerConfig::default(),
        FilterSpec::Kf {
            measurement_m2: 0.25,
            process_m2: 0.05,
        },
    );
    let mut pointing = Pointing::new(PointingConfig::default());
    let mut engagement = Engagement::new(
        EngagementConfig::default(),
        Target {
            system: 1,
            component: 1,
            gimbal_device_id: 0,
        },
    );
    let planner_config = PlannerConfig {
        wind_ned_m_s: s.world.wind.mean_ned_m_s.into(),
        ..Default::default()
    };
    let latency_s = planner_config.release_latency_s;
    let mut release_at: Option<f64> = None;
    let mut planner = Planner::new(planner_config);
    let mut operator = Operator {
        key: SigningKey::from_bytes(&[5u8; 32]),
        authorized: None,
        nonce: 0,
    };
    let mut authorizer = Authorizer::new(VEHICLE, &[OperatorKey::of(1, &operator.key)])?;
    let mut tracks = None;
    let mut taken = 0;
    let mut last_refusal = RefusalReason::NoConfirmedTrack;
    let control_every = ((0.05 / s.step_s).round() as u64).max(1);
    let mut k = 0u64;
    while world.time_s() < limit_s {
        let t = world.time_s();
        let now = ns(t);
        let observations = sensing.step(&mut world)?.observations;
        tracks = fuse(&mut tracker, &observations, now, &mut taken).or(tracks);
        if k % control_every == 0 {
            let (_, rates) = pointing.command(
                now,
                tracks.as_ref(),
                sensing.uav.as_ref(),
                sensing.gimbal.as_ref(),
            );
            autopilot.point_gimbal(GimbalTarget::Rates(Rates {
                yaw_rad_s: rates.yaw_rad_s,
                tilt_rad_s: rates.tilt_rad_s,
            }));
            let primary = tracks.as_ref().and_then(|t| t.primary().copied());
            operator.follow(primary.as_ref(), &mut authorizer)?;
            let decision = planner.step(
                &Inputs {
                    now_ns: now,
                    now_unix_ms: UNIX_MS,
                    track: primary.as_ref(),
                    uav: sensing.uav.as_ref(),
                    health: None,
                    vehicle: None,
                },
                &authorizer,
            );
            if decision.plan.refusal != RefusalReason::None {
                last_refusal = decision.plan.refusal;
            }
            if let Some(g) = decision.guidance {
                let heading = sensing.uav.as_ref().map(heading_rad);
                fly(&g, heading, now, &mut engagement, &mut autopilot, &world);
            }
            if decision.release.is_some() {
                release_at.get_or_insert(t + latency_s);
            }
        }
        // The gripper opens after the release latency the planner plans with.
        if release_at.is_some_and(|at| t >= at) {
            let _ = autopilot.release(&mut world);
        }
        let commands = autopilot.commands(&world, &s.mission, &s.gimbal_script);
        world.step(s.step_s, &commands);
        k += 1;
        if let Some(impact) = world.payload().impact() {
            let d = impact.point_ned_m - impact.target_ned_m;
            return Ok(Ending::Landed {
                miss_m: impact.miss_m,
                offset: Vector3::new(d.x, d.y, 0.0),
            });
        }
    }
    Ok(Ending::NoRelease(last_refusal))
}

pub fn run(scenario: &Path, runs: u64, out: &Path, json: bool) -> anyhow::Result<()> {
    let scenario = Scenario::load(scenario)?;
    anyhow::ensure!(runs > 0, "--runs must be at least 1");
    let started = Instant::now();
    let bar = indicatif::ProgressBar::new(runs);
    let (mut misses, mut offsets, mut refusals) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..runs {
        match engagement(&scenario, scenario.seed + i, scenario.duration_s.min(45.0))
            .with_context(|| format!("run {i}"))?
        {
            Ending::Landed { miss_m, offset } => {
                misses.push(miss_m);
                offsets.push(offset);
            }
            Ending::NoRelease(why) => refusals.push(why),
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let max = misses.iter().copied().fold(0.0, f64::max);
    let stats = (!misses.is_empty()).then(|| {
        let mean = offsets.iter().sum::<Vector3<f64>>() / offsets.len() as f64;
        Dispersion::from_misses(misses.clone(), mean)
    });
    let mut reasons: Vec<(String, usize)> = Vec::new();
    for r in &refusals {
        let name = format!("{r:?}");
        match reasons.iter_mut().find(|(n, _)| *n == name) {
            Some((_, c)) => *c += 1,
            None => reasons.push((name, 1)),
        }
    }
    if json {
        println!(
            "{}",
            serde_json::json!({
                "scenario": scenario.name, "runs": runs, "released": misses.len(),
                "cep50_m": stats.map(|d| d.cep50_m), "r95_m": stats.map(|d| d.r95_m),
                "max_m": max, "refusals": reasons, "wall_s": wall_s,
            })
        );
    } else {
        println!(
            "scenario          {} x {runs} seeds from {}",
            scenario.name, scenario.seed
        );
        println!(
            "released          {} ({} runs without a release)",
            misses.len(),
            refusals.len()
        );
        if let Some(d) = stats {
            crate::sim::print_spread(&d, max, true);
        }
        for (name, count) in &reasons {
            println!("no release        {count} x last refusal {name}");
        }
        println!(
            "wall              {wall_s:.1} s ({:.2} s per engagement)",
            wall_s / runs as f64
        );
    }
    if !offsets.is_empty() {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let path = out.join(format!("drops-{}.svg", scenario.name));
        let circle = |r: f64| Series {
            name: if r == 0.5 { "0.5 m" } else { "1 m" },
            points: (0..=64)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / 64.0;
                    (r * a.sin(), r * a.cos())
                })
                .collect(),
            dots: false,
        };
        line_chart(
            &path,
            &format!(
                "{}: impacts around the target ({} drops)",
                scenario.name,
                offsets.len()
            ),
            ("east of the target (m)", "north of the target (m)"),
            &[
                Series {
                    name: "impact",
                    points: offsets.iter().map(|o| (o.y, o.x)).collect(),
                    dots: true,
                },
                circle(0.5),
                circle(1.0),
            ],
            0,
            true,
        )?;
        if !json {
            println!("scatter plot      {}", path.display());
        }
    }
    Ok(())
}
