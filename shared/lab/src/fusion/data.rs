//! Where the observations come from: the measurement-level simulator's platforms, static
//! and moving training sets and Tab. 3's scenarios, and the rendering simulator's.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use trackdrop_sim::observations::{ObservationSim, Platform, Sensors, Simulated};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::target::TargetMotion;

use crate::rendered;
use crate::LabError;

pub(super) const HEIGHT_M: f64 = 80.0;
/// Gimbal scan amplitude; its frequency sets the gimbal rate.
pub(super) const SCAN_RAD: f64 = 0.08;

pub(super) fn platform(
    start: Vector3<f64>,
    speed_m_s: f64,
    heading_rad: f64,
    pitch_rate_rad_s: f64,
    gimbal_rate_rad_s: f64,
) -> Platform {
    let pitch_frequency_hz = 1.0;
    Platform {
        start_ned_m: start,
        height_m: HEIGHT_M,
        speed_m_s,
        heading_rad,
        pitch_amplitude_rad: pitch_rate_rad_s / (std::f64::consts::TAU * pitch_frequency_hz),
        pitch_frequency_hz,
        scan_amplitude_rad: SCAN_RAD,
        scan_frequency_hz: gimbal_rate_rad_s / (std::f64::consts::TAU * SCAN_RAD),
    }
}

/// A platform over the whole envelope and a place ahead of it, drawn from `rng`.
pub(super) fn random_platform(rng: &mut ChaCha8Rng) -> (Platform, Vector3<f64>) {
    let heading = rng.gen_range(-3.1..3.1);
    let speed = rng.gen_range(0.0..5.0);
    let p = platform(
        Vector3::zeros(),
        speed,
        heading,
        rng.gen_range(0.0..0.3),
        rng.gen_range(0.0..0.5),
    );
    let ahead = Vector3::new(heading.cos(), heading.sin(), 0.0) * rng.gen_range(0.0..60.0);
    let side = Vector3::new(-heading.sin(), heading.cos(), 0.0) * rng.gen_range(-20.0..20.0);
    (p, ahead + side)
}

/// Where Tab. 3's observations come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The measurement-level simulator with the height from a barometer, a bias held over
    /// each run: the paper's setup.
    Barometer,
    /// The same with the height from a downward rangefinder, the autopilot's height source:
    /// our variant.
    Rangefinder,
    /// The rendering simulator's scenarios through the pipeline's sensing half.
    Rendered,
    /// The same with RTK GPS and a rangefinder: our variant for the rendered pipeline, whose
    /// error is the autopilot's own position error.
    RenderedRtk,
}

impl Source {
    pub fn describe(self) -> &'static str {
        match self {
            Self::Barometer => "height from the barometer (a bias held over each run), as the paper",
            Self::Rangefinder => {
                "height from a rangefinder (0.1 m of noise per reading, no bias held over the run), our variant"
            }
            Self::Rendered => {
                "rendered: static-80m and test1-3, pixels through the colour detector and the geolocator"
            }
            Self::RenderedRtk => {
                "rendered as above with RTK GPS (2 cm) and a rangefinder's height (0.1 m per reading), our variant"
            }
        }
    }

    /// The key of this source's table in the JSON output.
    pub fn key(self) -> &'static str {
        match self {
            Self::Barometer => "barometer",
            Self::Rangefinder => "rangefinder",
            Self::Rendered => "rendered",
            Self::RenderedRtk => "rendered_rtk",
        }
    }

    /// How the figures of a variant are told from the paper's: a file name prefix and a title
    /// suffix; the barometer's figures keep the paper's names.
    pub(super) fn figure_tags(self) -> (&'static str, &'static str) {
        match self {
            Self::Barometer => ("", ""),
            Self::Rangefinder => ("rangefinder-", " (rangefinder height)"),
            Self::Rendered => ("rendered-", " (rendered)"),
            Self::RenderedRtk => ("rendered-rtk-", " (rendered, RTK and rangefinder)"),
        }
    }

    pub(super) fn figure(self, out: &Path, name: &str) -> PathBuf {
        out.join(format!("fusion-{}{name}.svg", self.figure_tags().0))
    }

    pub(super) fn title(self, title: &str) -> String {
        format!("{title}{}", self.figure_tags().1)
    }
}

/// One scenario's observations, and where the source can make it, the same run with only the
/// per-run errors.
pub(super) struct ScenarioRun {
    pub(super) name: String,
    pub(super) observations: Vec<Simulated>,
    pub(super) per_run_only: Option<PerRunOnly>,
}

/// A scenario run again with only the errors that stay the same over a run.
pub(super) struct PerRunOnly {
    /// Which errors those are.
    pub(super) errors: &'static str,
    pub(super) observations: Vec<Simulated>,
}

/// Everything one table is made of: the static runs the error model is fitted on, the moving
/// runs that share the tuning with them, and the scenarios scored.
pub(super) struct Data {
    /// What the static runs are, for the table's heading.
    pub(super) training: String,
    pub(super) static_runs: Vec<Vec<Simulated>>,
    pub(super) moving_runs: Vec<Vec<Simulated>>,
    pub(super) scenarios: Vec<ScenarioRun>,
}

pub(super) fn measured_data(sensors: Sensors) -> Data {
    let scenarios = measured_scenarios()
        .into_iter()
        .map(|scenario| {
            let observe = |sensors| {
                ObservationSim::new(sensors, scenario.seed).run(
                    &scenario.platform,
                    &scenario.target,
                    40.0,
                    15.0,
                )
            };
            ScenarioRun {
                name: scenario.name.to_owned(),
                observations: observe(sensors),
                per_run_only: Some(PerRunOnly {
                    errors: if sensors.baro_bias_sigma_m > 0.0 {
                        "barometer bias, GPS latency"
                    } else {
                        "GPS latency"
                    },
                    observations: observe(per_run_errors_only(sensors)),
                }),
            }
        })
        .collect();
    Data {
        training: format!(
            "60 static-target runs at {HEIGHT_M} m, 0-5 m/s, gimbal 0-0.5 rad/s, 10-20 Hz"
        ),
        static_runs: static_set(7, sensors),
        moving_runs: moving_set(8, sensors),
        scenarios,
    }
}

/// The rendering simulator's scenarios, loaded before any work starts so that a missing or
/// broken file is said at once, not after minutes of rendering.
pub struct RenderedScenarios {
    pub static_targets: Scenario,
    pub tests: [Scenario; 3],
}

impl RenderedScenarios {
    pub fn load(dir: &Path) -> Result<Self, LabError> {
        let load = |name: &str| rendered::load(&dir.join(format!("{name}.toml")));
        Ok(Self {
            static_targets: load("static-80m")?,
            tests: [load("test1")?, load("test2")?, load("test3")?],
        })
    }

    /// The same scenarios with RTK GPS and a rangefinder.
    pub(super) fn with_rtk_and_rangefinder(&self) -> Self {
        let precise = |scenario: &Scenario| {
            let mut scenario = scenario.clone();
            scenario.world.sensors = scenario.world.sensors.with_rtk_and_rangefinder();
            scenario
        };
        Self {
            static_targets: precise(&self.static_targets),
            tests: self.tests.each_ref().map(precise),
        }
    }
}

/// The rendered protocol: the error model from the static scenario, the tuning on it and on
/// each test scenario varied (`rendered::varied`), the table on the tests as they are.
pub(super) fn rendered_data(scenarios: &RenderedScenarios) -> Result<Data, LabError> {
    let static_targets = &scenarios.static_targets;
    let static_run = rendered::observe(static_targets)?;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut moving_runs, mut runs) = (Vec::new(), Vec::new());
    for (k, test) in (1..).zip(&scenarios.tests) {
        moving_runs.push(rendered::observe(&rendered::varied(test, &mut rng))?);
        runs.push(ScenarioRun {
            name: format!("Test{k}"),
            observations: rendered::observe(test)?,
            per_run_only: None,
        });
    }
    Ok(Data {
        training: format!("{}: {}", static_targets.name, static_targets.description),
        static_runs: vec![static_run],
        moving_runs,
        scenarios: runs,
    })
}

/// Static targets seen over the whole envelope, one run per target: the paper's training set,
/// on which the error model is fitted.
pub(super) fn static_set(seed: u64, sensors: Sensors) -> Vec<Vec<Simulated>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..60)
        .map(|run| {
            let (p, at_ned_m) = random_platform(&mut rng);
            let target = TargetMotion::Stopped { at_ned_m };
            let mut sim = ObservationSim::new(sensors, seed * 1000 + run);
            sim.run(&p, &target, 10.0, rng.gen_range(10.0..20.0))
        })
        .collect()
}

/// Moving targets of every kind the scenarios have (straight, weaving, turning), with their
/// own seeds and parameters drawn anew: with the static runs, the set every filter's free
/// constants are tuned on. Tuning on static targets alone favours process noise that is too
/// low for a target that manoeuvres.
pub(super) fn moving_set(seed: u64, sensors: Sensors) -> Vec<Vec<Simulated>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..30)
        .map(|run| {
            let (p, start_ned_m) = random_platform(&mut rng);
            let course: f64 = rng.gen_range(-3.1..3.1);
            let speed = rng.gen_range(0.5..3.0);
            let velocity_ned_m_s = Vector3::new(course.cos(), course.sin(), 0.0) * speed;
            let target = match run % 3 {
                0 => TargetMotion::ConstantVelocity {
                    start_ned_m,
                    velocity_ned_m_s,
                },
                1 => TargetMotion::Weaving {
                    start_ned_m,
                    velocity_ned_m_s,
                    amplitude_m: rng.gen_range(1.0..4.0),
                    period_s: rng.gen_range(6.0..12.0),
                },
                _ => TargetMotion::Turning {
                    start_ned_m,
                    radius_m: rng.gen_range(10.0..25.0),
                    speed_m_s: speed,
                },
            };
            let mut sim = ObservationSim::new(sensors, seed * 1000 + run);
            sim.run(&p, &target, 20.0, rng.gen_range(10.0..20.0))
        })
        .collect()
}

/// The sensors' errors that stay the same over a run (the barometer's bias, the GPS latency at
/// constant speed), without the ones that change from observation to observation: what a filter
/// of these observations cannot average away. The same seed draws the same bias.
pub(super) fn per_run_errors_only(sensors: Sensors) -> Sensors {
    Sensors {
        timing_sigma_s: 0.0,
        pixel_sigma_px: 0.0,
        gps_sigma_m: 0.0,
        height_sigma_m: 0.0,
        attitude_sigma_rad: 0.0,
        gimbal_sigma_rad: 0.0,
        ..sensors
    }
}

/// A moving-target scenario of the measurement-level simulator.
pub(super) struct MeasuredScenario {
    pub(super) name: &'static str,
    pub(super) platform: Platform,
    pub(super) target: TargetMotion,
    pub(super) seed: u64,
}

pub(super) fn measured_scenarios() -> Vec<MeasuredScenario> {
    vec![
        MeasuredScenario {
            name: "Test1",
            platform: platform(Vector3::new(-30.0, 0.0, 0.0), 2.0, 0.0, 0.15, 0.3),
            target: TargetMotion::ConstantVelocity {
                start_ned_m: Vector3::new(0.0, 5.0, 0.0),
                velocity_ned_m_s: Vector3::new(1.5, 0.5, 0.0),
            },
            seed: 101,
        },
        MeasuredScenario {
            name: "Test2",
            platform: platform(Vector3::new(-40.0, -10.0, 0.0), 3.0, 0.2, 0.25, 0.45),
            target: TargetMotion::Weaving {
                start_ned_m: Vector3::new(0.0, 0.0, 0.0),
                velocity_ned_m_s: Vector3::new(2.0, 0.0, 0.0),
                amplitude_m: 3.0,
                period_s: 8.0,
            },
            seed: 202,
        },
        MeasuredScenario {
            name: "Test3",
            platform: platform(Vector3::new(-20.0, 20.0, 0.0), 0.5, -0.5, 0.1, 0.2),
            target: TargetMotion::Turning {
                start_ned_m: Vector3::new(0.0, 0.0, 0.0),
                radius_m: 15.0,
                speed_m_s: 2.0,
            },
            seed: 303,
        },
    ]
}
