//! `eval drops`: Monte Carlo of whole engagements, in-process and as fast as the CPU
//! allows, with the library code the services run: the sensing half (`sensing.rs`: world,
//! rendered camera, colour detector, geolocator), the fusion tracker, the gimbal's damped
//! Jacobian and the planner with its envelope and authorization.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use ed25519_dalek::SigningKey;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trackdrop_authorization::{sign_authorization, Authorizer, OperatorKey};
use trackdrop_ballistics::dispersion::{Dispersion, Spread};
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
use trackdrop_render::{one_thread_per_call, GroundTexture, SimCamera};
use trackdrop_sim::autopilot::{Autopilot, FlightMode, GimbalTarget};
use trackdrop_sim::payload::{ImpactRecord, Payload};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::vehicle::Setpoint;
use trackdrop_sim::world::World;

use crate::inputs::{Drawn, InputErrors};
use crate::parallel::{map_runs, Threads};
use crate::plot::{create_folder, line_chart, Series};
use crate::sensing::{ns, Frames, Sensing};
use crate::LabError;

/// How one engagement ended.
pub(crate) enum Ending {
    Landed {
        miss_m: f64,
        offset: Vector3<f64>,
        /// The planner's prediction for this release, as it gated on it.
        predicted: Option<Dispersion>,
    },
    /// No release before the time ran out; the planner's last refusal.
    NoRelease(RefusalReason),
}

/// A campaign's endings, added up.
#[derive(Default)]
pub(crate) struct Outcomes {
    impacts: Vec<(f64, Vector3<f64>)>,
    predicted: Vec<Dispersion>,
    refusals: Vec<(RefusalReason, usize)>,
}

impl Outcomes {
    pub(crate) fn add(&mut self, ending: Ending) {
        match ending {
            Ending::Landed {
                miss_m,
                offset,
                predicted,
            } => {
                self.impacts.push((miss_m, offset));
                self.predicted.extend(predicted);
            }
            Ending::NoRelease(why) => match self.refusals.iter_mut().find(|(r, _)| *r == why) {
                Some((_, count)) => *count += 1,
                None => self.refusals.push((why, 1)),
            },
        }
    }

    pub(crate) fn released(&self) -> usize {
        self.impacts.len()
    }

    pub(crate) fn spread(&self) -> Option<Spread> {
        Spread::of(&self.impacts)
    }

    /// The medians of the planner's CEP50 and R95 at each release: what it expected the
    /// campaign's to be.
    pub(crate) fn predicted(&self) -> Option<Predicted> {
        let median = |of: fn(&Dispersion) -> f64| {
            let mut sorted: Vec<f64> = self.predicted.iter().map(of).collect();
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len();
            (n > 0).then(|| 0.5 * (sorted[(n - 1) / 2] + sorted[n / 2]))
        };
        Some(Predicted {
            cep50_m: median(|d| d.cep50_m)?,
            r95_m: median(|d| d.r95_m)?,
        })
    }

    /// Achieved CEP50 over the predicted one.
    pub(crate) fn cep50_ratio(&self) -> Option<f64> {
        Some(self.spread()?.dispersion.cep50_m / self.predicted()?.cep50_m)
    }

    /// The 90% interval of that ratio, by resampling the impacts 1000 times (a fixed seed,
    /// so the same campaign gives the same interval); the prediction is held as it is.
    pub(crate) fn cep50_ratio_interval(&self) -> Option<(f64, f64)> {
        let predicted = self.predicted()?.cep50_m;
        let n = self.impacts.len();
        if n < 2 {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let mut ratios: Vec<f64> = (0..1000)
            .map(|_| {
                let resampled = (0..n)
                    .map(|_| self.impacts[rng.gen_range(0..n)].0)
                    .collect();
                Dispersion::from_misses(resampled, Vector3::zeros()).cep50_m / predicted
            })
            .collect();
        ratios.sort_by(f64::total_cmp);
        Some((ratios[50], ratios[949]))
    }

    pub(crate) fn into_refusals(self) -> Vec<(RefusalReason, usize)> {
        self.refusals
    }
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
    ) -> Result<(), LabError> {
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

/// How a campaign runs: the planner's config (its wind and drag aside, which each run's
/// inputs give), what the planner and the hardware get, what the camera renders, and over how
/// many threads (of which only the planner and the inputs change a run's figures).
#[derive(Debug, Clone)]
pub struct Options {
    pub planner: PlannerConfig,
    pub inputs: InputErrors,
    pub frames: Frames,
    pub threads: Threads,
}

/// A planner config from a TOML file of the planner service's keys for the planner itself
/// (those of `PlannerConfig`: not `rate_hz` nor `operators`), range-checked; the defaults the
/// deploy flies without one.
pub fn planner_config(path: Option<&Path>) -> Result<PlannerConfig, LabError> {
    Ok(trackdrop_config::load_config(path)?)
}

impl Options {
    /// Sets the process up for the runs: OpenCV on the calling thread alone when the runs
    /// already fill the cores.
    pub(crate) fn prepare(&self) -> Result<(), LabError> {
        if self.threads.count() > 1 {
            one_thread_per_call()?;
        }
        Ok(())
    }
}

/// One campaign's common ground: the scenario, the planner's config (its wind and drag
/// aside), the field, the input errors and the time limit.
pub(crate) struct Campaign<'a> {
    scenario: Scenario,
    planner: PlannerConfig,
    ground: Arc<GroundTexture>,
    options: &'a Options,
    limit_s: f64,
}

impl<'a> Campaign<'a> {
    pub(crate) fn new(
        scenario: Scenario,
        planner: PlannerConfig,
        ground: Arc<GroundTexture>,
        options: &'a Options,
    ) -> Self {
        Self {
            limit_s: scenario.duration_s.min(45.0),
            scenario,
            planner,
            ground,
            options,
        }
    }

    /// Run `seed`'s scenario, whose payload has the drawn drag, and the planner's config,
    /// which knows the nominal drag and the estimated wind.
    fn run(&self, drawn: &Drawn, seed: u64) -> (Scenario, PlannerConfig) {
        let nominal_drag = self.scenario.world.payload_drag;
        let mut scenario = Scenario {
            seed,
            ..self.scenario.clone()
        };
        scenario.world.payload_drag = nominal_drag.scaled(drawn.drag_factor);
        let planner = PlannerConfig {
            wind_ned_m_s: (scenario.world.wind.mean_ned_m_s + drawn.wind_error_ned_m_s).into(),
            drag: nominal_drag,
            ..self.planner.clone()
        };
        (scenario, planner)
    }
}

pub(crate) fn engagement(campaign: &Campaign, seed: u64) -> Result<Ending, LabError> {
    let drawn = campaign.options.inputs.draw(seed);
    let (scenario, planner_config) = campaign.run(&drawn, seed);
    let s = &scenario;
    let mut world = World::new(s.world.clone(), seed);
    let mut autopilot = Autopilot::new(s.airborne_at_start());
    let mut sensing = Sensing::with_ground(
        s,
        Arc::clone(&campaign.ground),
        campaign.options.frames,
        &campaign.options.inputs,
    )?;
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
    let gripper_s = (planner_config.release_latency_s + drawn.gripper_error_s).max(0.0);
    let mut release_at: Option<(f64, Option<Dispersion>)> = None;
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
    while world.time_s() < campaign.limit_s {
        // Once the payload has let go, its fall is the world's physics alone (the sensors draw
        // from a stream of their own), so the frames, tracks and guidance after it are skipped:
        // a sixth of an engagement, and the same impact to the last bit.
        if !matches!(world.payload(), Payload::Carried) {
            let commands = autopilot.commands(&world, &s.mission, &s.gimbal_script);
            world.step(s.step_s, &commands);
            if let Some(impact) = world.payload().impact() {
                let predicted = release_at.and_then(|(_, predicted)| predicted);
                return Ok(landed(impact, predicted));
            }
            continue;
        }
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
                release_at.get_or_insert((t + gripper_s, decision.predicted));
            }
        }
        // The gripper opens after its own delay, which the planner knows only as a nominal.
        if release_at.is_some_and(|(at, _)| t >= at) {
            let _ = autopilot.release(&mut world);
        }
        let commands = autopilot.commands(&world, &s.mission, &s.gimbal_script);
        world.step(s.step_s, &commands);
        k += 1;
    }
    Ok(Ending::NoRelease(last_refusal))
}

fn landed(impact: &ImpactRecord, predicted: Option<Dispersion>) -> Ending {
    let d = impact.point_ned_m - impact.target_ned_m;
    Ending::Landed {
        miss_m: impact.miss_m,
        offset: Vector3::new(d.x, d.y, 0.0),
        predicted,
    }
}

/// What the planner predicted of a campaign's releases: the medians over them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Predicted {
    pub cep50_m: f64,
    pub r95_m: f64,
}

/// The report of `eval drops`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DropsReport {
    pub scenario: String,
    /// The seed of the first run; run `i` has `seed + i`.
    pub seed: u64,
    pub runs: u64,
    pub inputs: InputErrors,
    pub frames: Frames,
    /// The threads the runs were spread over; the figures do not depend on it.
    pub threads: usize,
    /// The planner's, which scales its prediction's main term (the target fit's spread).
    pub fit_variance_inflation: f64,
    pub released: usize,
    /// Of the runs that released.
    #[serde(flatten)]
    pub spread: Option<Spread>,
    /// The planner's CEP50 and R95 at each release (medians), to hold against the achieved.
    pub predicted: Option<Predicted>,
    /// Achieved CEP50 over predicted, and its 90% bootstrap interval.
    pub cep50_ratio: Option<f64>,
    pub cep50_ratio_interval: Option<(f64, f64)>,
    /// The runs without a release, by the planner's last refusal.
    pub refusals: Vec<(RefusalReason, usize)>,
    pub wall_s: f64,
    /// The scatter plot of the impacts, if there were any.
    pub plot: Option<PathBuf>,
}

/// The campaign's goals (design brief): CEP50 and R95 of the impacts.
pub const CEP50_GOAL_M: f64 = 0.5;
pub const R95_GOAL_M: f64 = 1.0;

/// `runs` engagements of `scenario`, seeds counting up from its own, over `threads`; calls
/// `progress` after each, and draws the impacts into `out`. Each run depends on its seed
/// alone, so the report is the same whatever `threads` is. The runs fly over one field, the
/// scenario's own (the texture its seed generates, as the SIL renders it); everything else
/// (wind, noise, target, sensors) is drawn per run.
pub fn evaluate(
    scenario: &Scenario,
    runs: u64,
    options: &Options,
    out: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<DropsReport, LabError> {
    if runs == 0 {
        return Err(LabError::NoRuns);
    }
    let started = Instant::now();
    let campaign = Campaign::new(
        scenario.clone(),
        options.planner.clone(),
        SimCamera::ground_of(scenario)?,
        options,
    );
    options.prepare()?;
    let endings = map_runs(
        runs as usize,
        options.threads,
        |run| engagement(&campaign, scenario.seed + run as u64),
        progress,
    );
    let mut outcomes = Outcomes::default();
    for (run, ending) in (0..).zip(endings) {
        outcomes.add(ending.map_err(|source| LabError::Run {
            run,
            source: Box::new(source),
        })?);
    }
    let wall_s = started.elapsed().as_secs_f64();
    let plot = if outcomes.released() == 0 {
        None
    } else {
        Some(scatter_plot(&scenario.name, &outcomes.impacts, out)?)
    };
    Ok(DropsReport {
        scenario: scenario.name.clone(),
        seed: scenario.seed,
        runs,
        inputs: options.inputs,
        frames: options.frames,
        threads: options.threads.count(),
        fit_variance_inflation: options.planner.fit_variance_inflation,
        released: outcomes.released(),
        spread: outcomes.spread(),
        predicted: outcomes.predicted(),
        cep50_ratio: outcomes.cep50_ratio(),
        cep50_ratio_interval: outcomes.cep50_ratio_interval(),
        refusals: outcomes.into_refusals(),
        wall_s,
        plot,
    })
}

/// The impacts around the target with the 0.5 m and 1 m circles; returns the plot's path.
fn scatter_plot(
    name: &str,
    impacts: &[(f64, Vector3<f64>)],
    out: &Path,
) -> Result<PathBuf, LabError> {
    create_folder(out)?;
    let path = out.join(format!("drops-{name}.svg"));
    let circle = |r: f64| Series {
        name: if r == CEP50_GOAL_M { "0.5 m" } else { "1 m" },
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
            "{name}: impacts around the target ({} drops)",
            impacts.len()
        ),
        ("east of the target (m)", "north of the target (m)"),
        &[
            Series {
                name: "impact",
                points: impacts.iter().map(|(_, o)| (o.y, o.x)).collect(),
                dots: true,
            },
            circle(CEP50_GOAL_M),
            circle(R95_GOAL_M),
        ],
        0,
        true,
    )?;
    Ok(path)
}

impl fmt::Display for DropsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "scenario          {} x {} seeds from {}",
            self.scenario, self.runs, self.seed
        )?;
        let i = &self.inputs;
        writeln!(
            f,
            "inputs            {}: planner's wind +-{} m/s, drag +-{}%, gripper +-{} ms (1 sigma), >= {}% frames lost, camera jitter {}",
            i.name,
            i.wind_sigma_m_s,
            i.drag_sigma_fraction * 100.0,
            i.gripper_sigma_s * 1e3,
            i.frame_drop_probability * 100.0,
            if i.camera_jitter { "the scenario's" } else { "none" }
        )?;
        writeln!(f, "frames            {:?}", self.frames)?;
        writeln!(
            f,
            "released          {} ({} runs without a release)",
            self.released,
            self.runs - self.released as u64
        )?;
        if let Some(spread) = &self.spread {
            write!(f, "{spread}")?;
            if let Some(p) = self.predicted {
                let d = &spread.dispersion;
                writeln!(
                    f,
                    "predicted         CEP50 {:.3} m, R95 {:.3} m (the planner's at release, medians); achieved/predicted {:.2} and {:.2}",
                    p.cep50_m,
                    p.r95_m,
                    d.cep50_m / p.cep50_m,
                    d.r95_m / p.r95_m
                )?;
                if let Some((lo, hi)) = self.cep50_ratio_interval {
                    writeln!(
                        f,
                        "                  CEP50's ratio {lo:.2}-{hi:.2} (90% bootstrap)"
                    )?;
                }
            }
            writeln!(
                f,
                "goals             CEP50 <= {CEP50_GOAL_M} m, R95 <= {R95_GOAL_M} m"
            )?;
        }
        for (why, count) in &self.refusals {
            writeln!(f, "no release        {count} x last refusal {why:?}")?;
        }
        writeln!(
            f,
            "wall              {:.1} s on {} threads ({:.2} s per engagement)",
            self.wall_s,
            self.threads,
            self.wall_s / self.runs as f64
        )?;
        if let Some(plot) = &self.plot {
            writeln!(f, "scatter plot      {}", plot.display())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use trackdrop_authorization::Authorizer;

    use super::*;
    use crate::sensing::tests::{drop_20m, sense};

    fn operator_and_authorizer() -> (Operator, Authorizer) {
        let key = SigningKey::from_bytes(&[5u8; 32]);
        let authorizer = Authorizer::new(VEHICLE, &[OperatorKey::of(1, &key)]).unwrap();
        let operator = Operator {
            key,
            authorized: None,
            nonce: 0,
        };
        (operator, authorizer)
    }

    fn track(id: u32, status: TrackStatus) -> Track {
        Track {
            id,
            status,
            ..Default::default()
        }
    }

    #[test]
    fn the_operator_authorizes_a_confirmed_track_once_and_a_reacquired_one_anew() {
        let (mut operator, mut authorizer) = operator_and_authorizer();
        operator
            .follow(Some(&track(3, TrackStatus::Tentative)), &mut authorizer)
            .unwrap();
        assert_eq!(
            authorizer.check(3, UNIX_MS),
            Err(RefusalReason::NotAuthorized)
        );
        for _ in 0..3 {
            operator
                .follow(Some(&track(3, TrackStatus::Confirmed)), &mut authorizer)
                .unwrap();
        }
        assert!(authorizer.check(3, UNIX_MS).is_ok());
        assert_eq!((authorizer.accepted(), operator.nonce), (1, 1));
        operator
            .follow(Some(&track(4, TrackStatus::Confirmed)), &mut authorizer)
            .unwrap();
        assert!(authorizer.check(4, UNIX_MS).is_ok());
        assert_eq!((authorizer.accepted(), operator.nonce), (2, 2));
    }

    /// The first 1.5 s of an engagement's sensing (world, rendered frames, detector, locator).
    fn first_observations(scenario: &Scenario, seed: u64) -> Vec<Observation> {
        let s = Scenario {
            seed,
            ..scenario.clone()
        };
        let mut seen = Vec::new();
        sense(&s, 1.5, |_, observations| seen.extend(observations));
        seen
    }

    #[test]
    fn runs_side_by_side_sense_exactly_what_they_sense_one_after_the_other() {
        // Nothing is shared between runs, OpenCV's state included, so threads change nothing.
        let scenario = drop_20m();
        let sense = |i: usize| first_observations(&scenario, 40 + i as u64);
        let alone = map_runs(2, Threads::ONE, sense, &|| {});
        let two = Threads::new(std::num::NonZeroUsize::new(2).unwrap());
        let side_by_side = map_runs(2, two, sense, &|| {});
        assert!(alone.iter().all(|seen| seen.len() > 5), "{alone:?}");
        // Bit for bit, NaN (the unset geodetic fields) included: Debug prints every f64 exactly.
        let bits = |runs: &[Vec<Observation>]| format!("{runs:?}");
        assert_ne!(
            bits(&alone[..1]),
            bits(&alone[1..]),
            "two seeds sensed the same"
        );
        assert_eq!(bits(&side_by_side), bits(&alone));
    }

    #[test]
    fn a_campaign_of_no_runs_is_refused() {
        let scenario = drop_20m();
        let out = tempfile::tempdir().unwrap();
        let options = Options {
            planner: PlannerConfig::default(),
            inputs: InputErrors::REALISTIC,
            frames: Frames::AroundPatches,
            threads: Threads::ONE,
        };
        let error = evaluate(&scenario, 0, &options, out.path(), &|| {}).unwrap_err();
        assert!(matches!(error, LabError::NoRuns), "{error}");
    }
}
