//! Scenario files (TOML, in deploy/scenarios): the world, the mission, the gimbal script, the
//! camera and the autopilot endpoints, with a seed, so a run is the same run every time. The
//! fast runner plays one in-process, as fast as the CPU allows, for Monte Carlo and tests.

use std::path::{Path, PathBuf};

use rand::Rng;
use serde::{Deserialize, Serialize};
use trackdrop_ballistics::release::{solve, ReleaseProblem, Target as LinearTarget};
use trackdrop_ballistics::Environment;
use trackdrop_config::{require, require_non_negative, require_positive, Invalid};
use trackdrop_geometry::geodesy::Wgs84;

use crate::autopilot::Autopilot;
use crate::mount::MountKind;
use crate::payload::ImpactRecord;
use crate::script::{GimbalScript, Mission};
use crate::world::{Truth, World, WorldConfig};

/// The simulated camera: the renderer's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSpec {
    pub width_px: u32,
    pub height_px: u32,
    /// Of the ideal pinhole; ignored when `calibration` is given.
    pub focal_px: f64,
    /// An OpenCV calibration file (YAML or JSON), relative to the scenario file.
    pub calibration: Option<PathBuf>,
    pub rate_hz: f64,
    pub exposure_s: f64,
    /// From exposure to the frame being published.
    pub latency_s: f64,
    pub jitter_s: f64,
    pub drop_probability: f64,
    /// One-sigma sensor noise in grey levels.
    pub noise_sigma: f64,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            width_px: 640,
            height_px: 480,
            focal_px: 500.0,
            calibration: None,
            rate_hz: 15.0,
            exposure_s: 0.008,
            latency_s: 0.03,
            jitter_s: 0.005,
            drop_probability: 0.0,
            noise_sigma: 2.0,
        }
    }
}

impl CameraSpec {
    /// Whether the way from the camera to the detector loses the next frame.
    pub fn loses_frame(&self, rng: &mut impl Rng) -> bool {
        rng.gen_bool(self.drop_probability)
    }

    /// A frame's delay beyond `latency_s`: up to `jitter_s`, uniform.
    pub fn jitter_draw_s(&self, rng: &mut impl Rng) -> f64 {
        self.jitter_s * rng.gen_range(0.0..=1.0)
    }
}

/// Where the simulated autopilot talks MAVLink, and where its local frame is on Earth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutopilotSpec {
    /// ArduPilot SITL's first serial port.
    pub tcp_listen: String,
    /// ArduPilot SITL's default GCS output; empty for none.
    pub udp_send: String,
    pub home: Wgs84,
    pub system_id: u8,
    /// Until a GCS asks for other rates with SET_MESSAGE_INTERVAL.
    pub default_rate_hz: f64,
    /// From a release command to the payload leaving the hook: a servo gripper's travel.
    pub gripper_delay_s: f64,
    /// The mount controller: the simulator's rate servo, or ArduPilot's servo mount.
    pub mount: MountKind,
}

impl Default for AutopilotSpec {
    fn default() -> Self {
        Self {
            tcp_listen: "127.0.0.1:5760".into(),
            udp_send: "127.0.0.1:14550".into(),
            home: Wgs84 {
                latitude_deg: 47.397742,
                longitude_deg: 8.545594,
                altitude_m: 488.0,
            },
            system_id: 1,
            default_rate_hz: 4.0,
            gripper_delay_s: 0.05,
            mount: MountKind::default(),
        }
    }
}

/// Who opens the gripper when no planner does.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReleaseScript {
    #[default]
    Never,
    At {
        t_s: f64,
    },
    /// Releases when paper eq 3 solved on the true states says now: the floor of what any
    /// planner could achieve with perfect knowledge.
    Oracle,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub seed: u64,
    pub duration_s: f64,
    /// The physics step.
    #[serde(default = "Scenario::default_step")]
    pub step_s: f64,
    pub world: WorldConfig,
    #[serde(default)]
    pub mission: Mission,
    #[serde(default)]
    pub gimbal_script: GimbalScript,
    #[serde(default)]
    pub release: ReleaseScript,
    #[serde(default)]
    pub camera: CameraSpec,
    #[serde(default)]
    pub autopilot: AutopilotSpec,
}

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("scenario {path} is not valid: {source}")]
    Parse {
        path: PathBuf,
        source: toml::de::Error,
    },
    #[error("scenario {path}: {source}")]
    Invalid {
        path: PathBuf,
        #[source]
        source: Invalid,
    },
}

impl Scenario {
    fn default_step() -> f64 {
        0.005
    }

    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.into(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// The scenario in `text`, the TOML of the file at `path`: the file's errors name it, and
    /// the calibration it names is relative to its folder.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let mut scenario: Scenario =
            toml::from_str(text).map_err(|source| ScenarioError::Parse {
                path: path.into(),
                source,
            })?;
        if let (Some(calibration), Some(dir)) = (&scenario.camera.calibration, path.parent()) {
            scenario.camera.calibration = Some(dir.join(calibration));
        }
        scenario
            .validate()
            .map_err(|source| ScenarioError::Invalid {
                path: path.into(),
                source,
            })?;
        Ok(scenario)
    }

    /// The checks that keep a run physical; each failure names the field.
    pub fn validate(&self) -> Result<(), Invalid> {
        let positive = [
            ("duration_s", self.duration_s),
            ("step_s", self.step_s),
            ("camera.rate_hz", self.camera.rate_hz),
            ("camera.focal_px", self.camera.focal_px),
            ("autopilot.default_rate_hz", self.autopilot.default_rate_hz),
            (
                "world.vehicle.velocity_time_constant_s",
                self.world.vehicle.velocity_time_constant_s,
            ),
            (
                "world.vehicle.max_yaw_rate_rad_s",
                self.world.vehicle.max_yaw_rate_rad_s,
            ),
            (
                "world.vehicle.max_attitude_rate_rad_s",
                self.world.vehicle.max_attitude_rate_rad_s,
            ),
            (
                "world.gimbal.time_constant_s",
                self.world.gimbal.time_constant_s,
            ),
            (
                "world.wind.gust_time_constant_s",
                self.world.wind.gust_time_constant_s,
            ),
            (
                "world.vehicle.max_horizontal_speed_m_s",
                self.world.vehicle.max_horizontal_speed_m_s,
            ),
            (
                "world.vehicle.max_vertical_speed_m_s",
                self.world.vehicle.max_vertical_speed_m_s,
            ),
            (
                "world.vehicle.max_acceleration_m_s2",
                self.world.vehicle.max_acceleration_m_s2,
            ),
        ];
        require_positive(&positive)?;
        require_non_negative(&[("world.wind.gust_sigma_m_s", self.world.wind.gust_sigma_m_s)])?;
        self.world
            .target
            .motion
            .validate()
            .map_err(|e| e.within("world.target.motion"))?;
        require(
            self.step_s <= 0.05,
            "step_s",
            self.step_s,
            "is too coarse for the dynamics (at most 0.05)",
        )?;
        require(
            (0.0..=1.0).contains(&self.autopilot.gripper_delay_s),
            "autopilot.gripper_delay_s",
            self.autopilot.gripper_delay_s,
            "is outside 0..1 s",
        )?;
        require(
            (0.0..=1.0).contains(&self.camera.drop_probability),
            "camera.drop_probability",
            self.camera.drop_probability,
            "is outside 0..1",
        )?;
        for (key, px) in [
            ("camera.width_px", self.camera.width_px),
            ("camera.height_px", self.camera.height_px),
        ] {
            require(px > 0, key, px, "must be at least 1")?;
        }
        Ok(())
    }

    pub fn airborne_at_start(&self) -> bool {
        self.world.ground_down_m - self.world.start_ned_m.z > 0.5
    }
}

/// What a fast run produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The truth at every `record_every_s`.
    pub truth: Vec<Truth>,
    pub impact: Option<ImpactRecord>,
    pub steps: u64,
}

/// Plays the scenario's scripts in-process: mission, gimbal script, release script. Stops at
/// the scenario's duration, or soon after an impact.
pub fn run_scripted(scenario: &Scenario, record_every_s: f64) -> RunRecord {
    run_scripted_with(scenario, record_every_s, |_| {})
}

/// [`run_scripted`], showing the world to `observe` after every step (a camera, a logger).
pub fn run_scripted_with(
    scenario: &Scenario,
    record_every_s: f64,
    mut observe: impl FnMut(&World),
) -> RunRecord {
    let mut world = World::new(scenario.world.clone(), scenario.seed);
    let mut autopilot =
        Autopilot::new(scenario.airborne_at_start()).with_mount(scenario.autopilot.mount);
    let record_every = ((record_every_s / scenario.step_s).round() as u64).max(1);
    let oracle_every = ((0.02 / scenario.step_s).round() as u64).max(1);
    let steps = (scenario.duration_s / scenario.step_s).round() as u64;
    let mut record = RunRecord {
        truth: Vec::new(),
        impact: None,
        steps: 0,
    };
    for k in 0..steps {
        if k % record_every == 0 {
            record.truth.push(world.truth());
        }
        let release_now = match scenario.release {
            ReleaseScript::Never => false,
            ReleaseScript::At { t_s } => world.time_s() >= t_s,
            ReleaseScript::Oracle => {
                k % oracle_every == 0 && oracle_says_now(&world, scenario.step_s)
            }
        };
        if release_now {
            // A refusal here only means the payload is already gone.
            let _ = autopilot.release(&mut world);
        }
        let commands = autopilot.commands(&world, &scenario.mission, &scenario.gimbal_script);
        world.step(scenario.step_s, &commands);
        record.steps += 1;
        observe(&world);
        if let Some(impact) = world.payload().impact() {
            record.impact = Some(*impact);
            record.truth.push(world.truth());
            break;
        }
    }
    record
}

fn oracle_says_now(world: &World, step_s: f64) -> bool {
    let truth = world.truth();
    let config = world.config();
    let problem = ReleaseProblem {
        uav_position_ned_m: truth.vehicle.position_ned_m,
        uav_velocity_ned_m_s: truth.vehicle.velocity_ned_m_s,
        target: LinearTarget {
            position_ned_m: truth.target_ned_m,
            velocity_ned_m_s: truth.target_velocity_ned_m_s,
            turn_rate_rad_s: 0.0,
        },
        ground_down_m: config.ground_down_m,
        latency_s: 0.0,
        horizon_s: 2.0,
        hit_radius_m: 3.0,
    };
    let env = Environment::new(config.payload_drag, config.wind.mean_ned_m_s);
    solve(&env, &problem).is_ok_and(|s| s.command_in_s <= 0.02 + step_s)
}
