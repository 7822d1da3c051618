//! One engagement in-process, as fast as the CPU allows, with the library code the services
//! run: the sensing half (`sensing.rs`: world, rendered camera, colour detector, geolocator),
//! the fusion tracker, the gimbal's damped Jacobian and the planner with its envelope and
//! authorization, the operator authorizing as `trackdrop authorize --follow` would. `eval
//! drops` and `eval envelope` run campaigns of them.

use std::path::Path;
use std::sync::Arc;

use ed25519_dalek::SigningKey;
use nalgebra::Vector3;
use trackdrop_authorization::{sign_authorization, Authorizer, OperatorKey};
use trackdrop_ballistics::dispersion::Dispersion;
use trackdrop_control::Rates;
use trackdrop_fusion::tracker::{Tracker, TrackerConfig};
use trackdrop_fusion::{FilterSpec, FusionConfig};
use trackdrop_mavlink::engagement::{Engagement, EngagementConfig};
use trackdrop_mavlink::profile::Autopilot as AutopilotProfile;
use trackdrop_mavlink::state::heading_rad;
use trackdrop_mavlink::Target;
use trackdrop_messages::{
    GuidanceSetpoint, Observation, RefusalReason, Track, TrackStatus, Tracks,
};
use trackdrop_planning::decision::{Inputs, Planner, PlannerConfig};
use trackdrop_pointing::{Pointing, PointingConfig};
use trackdrop_render::{one_thread_per_call, GroundTexture};
use trackdrop_sim::autopilot::{Autopilot, FlightMode, GimbalTarget};
use trackdrop_sim::payload::{ImpactRecord, Payload};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::vehicle::Setpoint;
use trackdrop_sim::world::World;

use crate::inputs::{Drawn, InputErrors};
use crate::parallel::Threads;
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
/// inputs give), the fusion's filter and tracker, what the planner and the hardware get, what
/// the camera renders, and over how many threads (of which only the planner, the fusion and
/// the inputs change a run's figures).
#[derive(Debug, Clone)]
pub struct Options {
    pub planner: PlannerConfig,
    pub fusion: Fusion,
    pub inputs: InputErrors,
    pub frames: Frames,
    pub threads: Threads,
}

/// A planner config from a TOML file of the planner service's keys for the planner itself
/// (those of `PlannerConfig`: not `rate_hz` nor `operators`), range-checked; the defaults the
/// deploy flies without one.
pub fn planner_config(path: Option<&Path>) -> Result<PlannerConfig, LabError> {
    trackdrop_config::load_config(path).map_err(|source| LabError::Config {
        service: "planner",
        source,
    })
}

/// The filter and the tracker rules the fusion service runs.
#[derive(Debug, Clone)]
pub struct Fusion {
    pub filter: FilterSpec,
    pub tracker: TrackerConfig,
}

impl Default for Fusion {
    /// The fusion service's defaults.
    fn default() -> Self {
        let config = FusionConfig::default();
        Self {
            filter: config.filter,
            tracker: config.tracker,
        }
    }
}

impl Fusion {
    /// From a fusion service's config file (the deploy's), its error model file read.
    pub fn load(path: &Path) -> Result<Self, LabError> {
        let config: FusionConfig =
            trackdrop_config::load_config(Some(path)).map_err(|source| LabError::Config {
                service: "fusion",
                source,
            })?;
        Ok(Self {
            filter: config.spec(trackdrop_config::read_text)?,
            tracker: config.tracker,
        })
    }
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
    let fusion = &campaign.options.fusion;
    let mut tracker = Tracker::new(fusion.tracker, fusion.filter);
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

#[cfg(test)]
mod tests {
    use trackdrop_authorization::Authorizer;

    use super::*;
    use crate::parallel::{map_runs, Threads};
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
    fn the_sil_deploys_fusion_is_what_a_campaign_flies_by_default() {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/sil/fusion.toml"
        ));
        let fusion = Fusion::load(path).unwrap();
        assert!(fusion.filter.validate().is_ok());
        // The adaptive alternative takes the fitted model from the file beside it.
        let dac_cv = Fusion::load(&path.with_file_name("fusion-dac-cv.toml")).unwrap();
        let FilterSpec::DacCv(c) = dac_cv.filter else {
            panic!("{:?}", dac_cv.filter);
        };
        assert_ne!(
            c.model,
            trackdrop_fusion::error_model::ErrorModel::unfitted()
        );
        let missing = Fusion::load(&path.with_file_name("no-such-fusion.toml")).unwrap_err();
        assert!(
            matches!(
                missing,
                LabError::Config {
                    service: "fusion",
                    ..
                }
            ),
            "{missing}"
        );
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
}
