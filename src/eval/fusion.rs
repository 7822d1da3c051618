//! `trackdrop eval fusion`: the paper's 5.1 protocol on simulated observations. Fit the
//! error model on static-target runs over the envelope of Tab. 2 (80 m, 0-5 m/s, gimbal
//! 0-0.5 rad/s, 10-20 Hz), tune every filter's free constants on those and on moving-target
//! runs, then run the five filters and our two variants (DAC-CV, DAC-IMM) on three
//! moving-target scenarios with identical inputs and report Tab. 3's mean, max and variance of
//! the position error, beside the floor that the per-run sensor errors set for any filter. All
//! of it with the height from the barometer, as the paper, and from a rangefinder, the variant
//! that removes most of that floor; with `--rendered`, once more on the rendering simulator's
//! scenarios through the pipeline's sensing half.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use trackdrop_fusion::baselines::{AukfConfig, EkfConfig};
use trackdrop_fusion::dac_cv::DacCvConfig;
use trackdrop_fusion::dac_imm::DacImmConfig;
use trackdrop_fusion::error_model::{ErrorModel, Features, FitQuality, ModelForm};
use trackdrop_fusion::filter::AdaptiveNoise;
use trackdrop_fusion::tracker::{Tracker, TrackerConfig};
use trackdrop_fusion::{FilterSpec, TargetFilter};
use trackdrop_sim::observations::{ObservationSim, Platform, Sensors, Simulated};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::target::TargetMotion;

use super::plot::{line_chart, Series};
use super::rendered;

const HEIGHT_M: f64 = 80.0;
/// Gimbal scan amplitude; its frequency sets the gimbal rate.
const SCAN_RAD: f64 = 0.08;

fn platform(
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
fn random_platform(rng: &mut ChaCha8Rng) -> (Platform, Vector3<f64>) {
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
enum Source {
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
    fn describe(self) -> &'static str {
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
    fn key(self) -> &'static str {
        match self {
            Self::Barometer => "barometer",
            Self::Rangefinder => "rangefinder",
            Self::Rendered => "rendered",
            Self::RenderedRtk => "rendered_rtk",
        }
    }

    /// How the figures of a variant are told from the paper's: a file name prefix and a title
    /// suffix; the barometer's figures keep the paper's names.
    fn figure_tags(self) -> (&'static str, &'static str) {
        match self {
            Self::Barometer => ("", ""),
            Self::Rangefinder => ("rangefinder-", " (rangefinder height)"),
            Self::Rendered => ("rendered-", " (rendered)"),
            Self::RenderedRtk => ("rendered-rtk-", " (rendered, RTK and rangefinder)"),
        }
    }

    fn figure(self, out: &Path, name: &str) -> PathBuf {
        out.join(format!("fusion-{}{name}.svg", self.figure_tags().0))
    }

    fn title(self, title: &str) -> String {
        format!("{title}{}", self.figure_tags().1)
    }
}

/// One scenario's observations, and where the source can make it, the same run with only the
/// per-run errors.
struct ScenarioRun {
    name: String,
    observations: Vec<Simulated>,
    per_run_only: Option<PerRunOnly>,
}

/// A scenario run again with only the errors that stay the same over a run.
struct PerRunOnly {
    /// Which errors those are.
    errors: &'static str,
    observations: Vec<Simulated>,
}

/// Everything one table is made of: the static runs the error model is fitted on, the moving
/// runs that share the tuning with them, and the scenarios scored.
struct Data {
    /// What the static runs are, for the table's heading.
    training: String,
    static_runs: Vec<Vec<Simulated>>,
    moving_runs: Vec<Vec<Simulated>>,
    scenarios: Vec<ScenarioRun>,
}

fn measured_data(sensors: Sensors) -> Data {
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
struct RenderedScenarios {
    static_targets: Scenario,
    tests: [Scenario; 3],
}

impl RenderedScenarios {
    fn load(dir: &Path) -> anyhow::Result<Self> {
        let load = |name: &str| rendered::load(&dir.join(format!("{name}.toml")));
        Ok(Self {
            static_targets: load("static-80m")?,
            tests: [load("test1")?, load("test2")?, load("test3")?],
        })
    }

    /// The same scenarios with RTK GPS and a rangefinder.
    fn with_rtk_and_rangefinder(&self) -> Self {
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
fn rendered_data(scenarios: &RenderedScenarios) -> anyhow::Result<Data> {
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
fn static_set(seed: u64, sensors: Sensors) -> Vec<Vec<Simulated>> {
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
fn moving_set(seed: u64, sensors: Sensors) -> Vec<Vec<Simulated>> {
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
fn per_run_errors_only(sensors: Sensors) -> Sensors {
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
struct MeasuredScenario {
    name: &'static str,
    platform: Platform,
    target: TargetMotion,
    seed: u64,
}

fn measured_scenarios() -> Vec<MeasuredScenario> {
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

#[derive(Debug, Clone, Copy, Serialize)]
struct Stats {
    mean_m: f64,
    max_m: f64,
    var_m2: f64,
}

fn stats(errors: &[f64]) -> Stats {
    let n = errors.len().max(1) as f64;
    let mean = errors.iter().sum::<f64>() / n;
    Stats {
        mean_m: mean,
        max_m: errors.iter().copied().fold(0.0, f64::max),
        var_m2: errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n,
    }
}

/// A filter's primary track: (observation index, estimate, truth) at each observation while
/// there is a primary.
type FilteredTrack = Vec<(usize, Vector3<f64>, Vector3<f64>)>;

/// The primary track's position at each observation, once there is one, with its truth.
fn filtered_track(spec: FilterSpec, observations: &[Simulated]) -> FilteredTrack {
    let mut tracker = Tracker::new(TrackerConfig::default(), spec);
    let mut track = Vec::new();
    for (k, s) in observations.iter().enumerate() {
        tracker.observe(&s.observation);
        tracker.maintain(s.observation.stamp_ns);
        if let Some(primary) = tracker.primary(s.observation.stamp_ns) {
            let estimate = primary.filter.predicted_at(s.observation.stamp_ns);
            track.push((k, estimate, s.truth_ned_m));
        }
    }
    track
}

/// Errors of a filtered track against the truth.
fn track_errors(track: &FilteredTrack) -> Vec<f64> {
    track
        .iter()
        .map(|(_, estimate, truth)| (estimate - truth).xy().norm())
        .collect()
}

/// What a filter is scored by in the tuning: its error where it has a primary track, and the
/// raw observation's error where it has none, so that losing the track never pays.
fn scored_errors(track: &FilteredTrack, observations: &[Simulated]) -> Vec<f64> {
    let mut errors: Vec<f64> = observations.iter().map(|s| s.error_m).collect();
    for ((k, _, _), e) in track.iter().zip(track_errors(track)) {
        errors[*k] = e;
    }
    errors
}

/// Fig. 3: the model's estimated error beside the true error, observation by observation, on
/// the first static runs of the training set.
fn plot_error_model(
    out: &Path,
    source: Source,
    model: &ErrorModel,
    samples: &[(Features, f64)],
) -> anyhow::Result<()> {
    let shown = &samples[..samples.len().min(300)];
    let series = [
        Series {
            name: "true error E",
            points: (0..)
                .zip(shown)
                .map(|(k, (_, e))| (f64::from(k), *e))
                .collect(),
            dots: true,
        },
        Series {
            name: "estimated error E^ (eq 15 model)",
            points: (0..)
                .zip(shown)
                .map(|(k, (f, _))| (f64::from(k), model.estimate(f)))
                .collect(),
            dots: false,
        },
    ];
    line_chart(
        &source.figure(out, "error-model"),
        &source.title("Fig. 3: estimated and true observation error (static targets, 80 m)"),
        ("observation", "error m"),
        &series,
        0,
        false,
    )
}

/// Fig. 4: the truth, the raw observations and each filter's primary track on the ground.
fn plot_tracks(
    out: &Path,
    source: Source,
    scenario: &str,
    observations: &[Simulated],
    tracks: &[(&str, FilteredTrack)],
) -> anyhow::Result<()> {
    let ne = |p: &Vector3<f64>| (p.y, p.x);
    let mut series = vec![
        Series {
            name: "observations",
            points: observations
                .iter()
                .map(|s| ne(&s.observation.point_ned_m))
                .collect(),
            dots: true,
        },
        Series {
            name: "truth",
            points: observations.iter().map(|s| ne(&s.truth_ned_m)).collect(),
            dots: false,
        },
    ];
    series.extend(tracks.iter().map(|(name, track)| Series {
        name,
        points: track.iter().map(|(_, estimate, _)| ne(estimate)).collect(),
        dots: false,
    }));
    line_chart(
        &source.figure(out, &format!("{}-tracks", scenario.to_lowercase())),
        &source.title(&format!(
            "Fig. 4: {scenario}, the target's track by each filter"
        )),
        ("east m", "north m"),
        &series,
        0,
        true,
    )
}

/// Fig. 5 (ours): each observation's error, where the source can make it the same
/// observation's error with only the per-run sensor errors, and the error of a few filters,
/// over the run: where the filters sit on that floor, no filter of these observations can do
/// better. The two runs share their seed, so their observations pair up by number unless a
/// geolocation is refused in one and not the other (rare; the floor's statistics do not depend
/// on the pairing).
fn plot_errors(
    out: &Path,
    source: Source,
    scenario: &str,
    observations: &[Simulated],
    per_run_only: Option<&PerRunOnly>,
    tracks: &[(&str, FilteredTrack)],
) -> anyhow::Result<()> {
    let raw = |set: &[Simulated]| -> Vec<(f64, f64)> {
        (0..)
            .zip(set)
            .map(|(k, s)| (f64::from(k), s.error_m))
            .collect()
    };
    let mut series = vec![Series {
        name: "observation error",
        points: raw(observations),
        dots: true,
    }];
    let floor = per_run_only.map(|p| (format!("per-run errors only ({})", p.errors), p));
    if let Some((name, p)) = &floor {
        series.push(Series {
            name,
            points: raw(&p.observations),
            dots: false,
        });
    }
    let shown = ["EKF", "DAC-KF", "DAC-IMM"];
    series.extend(
        tracks
            .iter()
            .filter(|(name, _)| shown.contains(name))
            .map(|(name, track)| Series {
                name,
                points: track
                    .iter()
                    .zip(track_errors(track))
                    .map(|((k, _, _), e)| (*k as f64, e))
                    .collect(),
                dots: false,
            }),
    );
    line_chart(
        &source.figure(out, &format!("{}-errors", scenario.to_lowercase())),
        &source.title(&format!(
            "Fig. 5: {scenario}, position error per observation"
        )),
        ("observation", "error m"),
        &series,
        0,
        false,
    )
}

/// Sets of training runs that count the same in the tuning, however many runs each holds.
type RunSets<'a> = [&'a [Vec<Simulated>]];

/// A filter's training score: its mean plus max error per run, averaged over each set's runs
/// (the max of all runs at once would let one unlucky run decide the tuning), then over the
/// sets (so that 60 static runs do not outvote 30 moving ones).
fn training_score(spec: FilterSpec, sets: &RunSets) -> f64 {
    let set_score = |runs: &[Vec<Simulated>]| {
        let per_run: f64 = runs
            .iter()
            .map(|run| {
                let s = stats(&scored_errors(&filtered_track(spec, run), run));
                s.mean_m + s.max_m
            })
            .sum();
        per_run / runs.len().max(1) as f64
    };
    sets.iter().map(|runs| set_score(runs)).sum::<f64>() / sets.len().max(1) as f64
}

/// The spec among `candidates` that scores best on the training set.
fn tuned(candidates: impl Iterator<Item = FilterSpec>, sets: &RunSets) -> FilterSpec {
    candidates
        .map(|spec| (training_score(spec, sets), spec))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, spec)| spec)
        .expect("at least one candidate")
}

/// The model predicts an error's expected size, so single errors scatter around it (a
/// Rayleigh-like spread of about half its mean); the means per decile of the estimate are what
/// it should meet.
fn decile_deviation(model: &ErrorModel, samples: &[(Features, f64)]) -> f64 {
    let mut pairs: Vec<(f64, f64)> = samples
        .iter()
        .map(|(f, e)| (model.estimate(f), *e))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let chunk = pairs.len().div_ceil(10).max(1);
    let deviations: Vec<f64> = pairs
        .chunks(chunk)
        .map(|bin| {
            let n = bin.len() as f64;
            let (estimate, truth) = bin
                .iter()
                .fold((0.0, 0.0), |(a, b), (e, t)| (a + e / n, b + t / n));
            (estimate - truth).abs() / truth
        })
        .collect();
    deviations.iter().sum::<f64>() / deviations.len() as f64
}

#[derive(Serialize)]
struct Row {
    scenario: String,
    observations: usize,
    filters: Vec<(&'static str, Stats)>,
    /// The raw error with only the per-run sensor errors: the floor for any filter.
    per_run_floor: Option<Floor>,
    /// The raw errors' mean (north, east), their rms scatter around it, and the part of the
    /// scatter that changes from one observation to the next (an estimate, which can come out
    /// a little above the scatter): what a filter can average away is at most that white part.
    raw_offset_ne_m: [f64; 2],
    raw_scatter_m: f64,
    raw_white_m: f64,
    /// Every filter tuned on this scenario's own truth: the most these models do here,
    /// whatever the training.
    hindsight: Hindsight,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct Floor {
    errors: &'static str,
    stats: Stats,
}

/// The raw errors' mean, north and east, the rms of their scatter around it, and the rms of
/// the white part of that scatter, from successive differences (a white error's difference has
/// twice its variance; an error that drifts slowly hardly differs from the one before).
fn offset_and_scatter(observations: &[Simulated]) -> ([f64; 2], f64, f64) {
    let n = observations.len().max(1) as f64;
    let error = |s: &Simulated| (s.observation.point_ned_m - s.truth_ned_m).xy();
    let mean = observations
        .iter()
        .map(error)
        .sum::<nalgebra::Vector2<f64>>()
        / n;
    let scatter = observations
        .iter()
        .map(|s| (error(s) - mean).norm_squared())
        .sum::<f64>()
        / n;
    let differences = observations
        .windows(2)
        .map(|pair| (error(&pair[1]) - error(&pair[0])).norm_squared())
        .sum::<f64>()
        / (n - 1.0).max(1.0);
    ([mean.x, mean.y], scatter.sqrt(), (differences / 2.0).sqrt())
}

/// The best that any filter of the table does on one scenario when tuned on that scenario's
/// own truth: over every filter's tuning grid, DAC-CV's widened to more acceleration noises and
/// measurement scales, the lowest mean error and the lowest max error, and whose they are.
/// Tuned on other runs no filter of these models does better, so where this misses a target,
/// none of them can meet it there.
#[derive(Debug, Clone, Copy, Serialize)]
struct Hindsight {
    mean_m: f64,
    mean_by: &'static str,
    max_m: f64,
    max_by: &'static str,
}

fn hindsight(
    grids: &[Vec<FilterSpec>; 7],
    model: ErrorModel,
    observations: &[Simulated],
) -> Hindsight {
    let wider_dac_cv = [0.01, 0.03, 0.1, 0.3, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0]
        .iter()
        .flat_map(|&acceleration_psd| {
            [0.25, 0.5, 1.0, 2.0, 4.0]
                .iter()
                .flat_map(move |&measurement_scale| {
                    [None, Some(5.99), Some(9.21)].map(move |robust_nis| {
                        FilterSpec::DacCv(DacCvConfig {
                            model,
                            measurement_scale,
                            acceleration_psd,
                            robust_nis,
                        })
                    })
                })
        });
    // Scored as the table scores every filter, so that the two compare.
    let scored: Vec<(&'static str, Stats)> = grids
        .iter()
        .flatten()
        .copied()
        .chain(wider_dac_cv)
        .map(|spec| {
            let track = filtered_track(spec, observations);
            (spec.name(), stats(&track_errors(&track)))
        })
        .collect();
    let best = |by: fn(&Stats) -> f64| {
        scored
            .iter()
            .min_by(|a, b| by(&a.1).total_cmp(&by(&b.1)))
            .map(|(name, s)| (*name, by(s)))
            .expect("every grid has candidates")
    };
    let (mean_by, mean_m) = best(|s| s.mean_m);
    let (max_by, max_m) = best(|s| s.max_m);
    Hindsight {
        mean_m,
        mean_by,
        max_m,
        max_by,
    }
}

/// Every filter's free constants, tuned on the same training runs (static and moving) by a
/// small grid on mean + max error, so that the comparison is between models, not tunings.
fn tuned_filters(grids: &[Vec<FilterSpec>; 7], training: &RunSets) -> [FilterSpec; 7] {
    grids
        .each_ref()
        .map(|grid| tuned(grid.iter().copied(), training))
}

/// The candidates each filter is tuned over, in the table's order.
fn candidate_grids(model: ErrorModel, measurement_m2: f64) -> [Vec<FilterSpec>; 7] {
    let process = [0.003, 0.01, 0.03, 0.1, 0.3];
    let accelerations = [0.1, 0.5, 2.0, 5.0];
    [
        process
            .iter()
            .map(|&q| FilterSpec::Kf {
                measurement_m2,
                process_m2: q,
            })
            .collect(),
        accelerations
            .iter()
            .map(|&a| {
                FilterSpec::Aukf(AukfConfig {
                    initial_measurement_m2: measurement_m2,
                    acceleration_psd: a,
                    ..Default::default()
                })
            })
            .collect(),
        [0.003, 0.005, 0.01]
            .iter()
            .flat_map(|&sigma| {
                accelerations.map(|a| {
                    FilterSpec::Ekf(EkfConfig {
                        los_sigma_rad: sigma,
                        acceleration_psd: a,
                    })
                })
            })
            .collect(),
        process
            .iter()
            .map(|&q| FilterSpec::ImprovedKf {
                sigma_at_reference_m: measurement_m2.sqrt() * 100.0 / HEIGHT_M,
                reference_range_m: 100.0,
                process_m2: q,
            })
            .collect(),
        [0.2, 0.5, 1.0, 2.0]
            .iter()
            .flat_map(|&lambda1_m2| {
                [0.1, 0.3, 1.0].iter().flat_map(move |&lambda2_m| {
                    [0.005, 0.02, 0.05, 0.2].map(move |lambda3_m3| FilterSpec::DacKf {
                        model,
                        adaptation: AdaptiveNoise {
                            lambda1_m2,
                            lambda2_m,
                            lambda3_m3,
                            ..Default::default()
                        },
                    })
                })
            })
            .collect(),
        [0.5, 1.0, 2.0]
            .iter()
            .flat_map(|&measurement_scale| {
                [None, Some(5.99), Some(9.21)]
                    .iter()
                    .flat_map(move |&robust_nis| {
                        accelerations.map(move |acceleration_psd| {
                            FilterSpec::DacCv(DacCvConfig {
                                model,
                                measurement_scale,
                                acceleration_psd,
                                robust_nis,
                            })
                        })
                    })
            })
            .collect(),
        [1.0, 2.0]
            .iter()
            .flat_map(|&measurement_scale| {
                [0.02, 0.1].iter().flat_map(move |&quiet_psd| {
                    [2.0, 5.0, 20.0].iter().flat_map(move |&manoeuvre_psd| {
                        [None, Some(5.99)].map(move |robust_nis| {
                            FilterSpec::DacImm(DacImmConfig {
                                model,
                                measurement_scale,
                                quiet_psd,
                                manoeuvre_psd,
                                stay_probability: 0.97,
                                robust_nis,
                            })
                        })
                    })
                })
            })
            .collect(),
    ]
}

/// Tab. 3 and its figures from one source of observations.
#[derive(Serialize)]
struct Evaluation {
    source: Source,
    training: String,
    error_model: ErrorModel,
    quality: FitQuality,
    decile_deviation: f64,
    filters: [FilterSpec; 7],
    scenarios: Vec<Row>,
}

fn evaluate(source: Source, data: &Data, out: &Path) -> anyhow::Result<Evaluation> {
    let samples: Vec<_> = data
        .static_runs
        .iter()
        .flatten()
        .map(|s| (s.observation.features, s.error_m))
        .collect();
    let (model, quality) = ErrorModel::fit(ModelForm::Eq15, &samples)?;
    let decile_deviation = decile_deviation(&model, &samples);
    let measurement_m2 =
        samples.iter().map(|(_, e)| e * e).sum::<f64>() / samples.len() as f64 / 2.0;
    let grids = candidate_grids(model, measurement_m2);
    let filters = tuned_filters(&grids, &[&data.static_runs, &data.moving_runs]);
    plot_error_model(out, source, &model, &samples)?;
    let raw_errors = |observations: &[Simulated]| {
        stats(&observations.iter().map(|s| s.error_m).collect::<Vec<_>>())
    };
    let mut rows = Vec::new();
    for run in &data.scenarios {
        let observations = &run.observations;
        let mut stats_by_filter = vec![("Original", raw_errors(observations))];
        let tracks: Vec<_> = filters
            .iter()
            .map(|spec| (spec.name(), filtered_track(*spec, observations)))
            .collect();
        for (name, track) in &tracks {
            stats_by_filter.push((*name, stats(&track_errors(track))));
        }
        plot_tracks(out, source, &run.name, observations, &tracks)?;
        plot_errors(
            out,
            source,
            &run.name,
            observations,
            run.per_run_only.as_ref(),
            &tracks,
        )?;
        let (raw_offset_ne_m, raw_scatter_m, raw_white_m) = offset_and_scatter(observations);
        rows.push(Row {
            scenario: run.name.clone(),
            raw_offset_ne_m,
            raw_scatter_m,
            raw_white_m,
            observations: observations.len(),
            filters: stats_by_filter,
            per_run_floor: run.per_run_only.as_ref().map(|p| Floor {
                errors: p.errors,
                stats: raw_errors(&p.observations),
            }),
            hindsight: hindsight(&grids, model, observations),
        });
    }
    Ok(Evaluation {
        source,
        training: data.training.clone(),
        error_model: model,
        quality,
        decile_deviation,
        filters,
        scenarios: rows,
    })
}

const MEAN_TARGET: f64 = 0.40;
const MAX_TARGET: f64 = 0.45;

impl Row {
    fn of(&self, name: &str) -> Stats {
        self.filters
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, s)| *s)
            .expect("every filter runs")
    }

    /// A filter's mean and max error as fractions of the raw observations'.
    fn of_raw(&self, name: &str) -> (f64, f64) {
        let (raw, s) = (self.of("Original"), self.of(name));
        (s.mean_m / raw.mean_m, s.max_m / raw.max_m)
    }
}

fn print_evaluation(e: &Evaluation) -> anyhow::Result<()> {
    let [a1, a2, a4, a5] = e.error_model.coefficients;
    println!("Tab. 3, {}.", e.source.describe());
    println!(
        "Error model (eq 15 form) fitted on {} observations of {}:",
        e.quality.samples, e.training
    );
    println!(
        "  A'1 = {a1:.4}, A'2 = {a2:.4}, A4 = {a4:.4}, A5 = {a5:.4}; R^2 = {:.3}",
        e.quality.r_squared
    );
    println!(
        "  mean |E^ - E| / E: {:.1}% per observation, {:.1}% per decile of E^ (paper 9.47%, target <= 10%)\n",
        e.quality.mean_relative_deviation * 100.0,
        e.decile_deviation * 100.0
    );
    let rows = &e.scenarios;
    let names: Vec<&str> = rows[0].filters.iter().map(|(n, _)| *n).collect();
    print!("{:<9} {:<11}", "Scenario", "Metrics");
    for n in &names {
        print!(" {n:>11}");
    }
    println!();
    for row in rows {
        for (metric, get) in [
            ("Mean error", (|s: &Stats| s.mean_m) as fn(&Stats) -> f64),
            ("Max error", |s| s.max_m),
            ("Var error", |s| s.var_m2),
        ] {
            print!(
                "{:<9} {:<11}",
                if metric == "Mean error" {
                    &row.scenario
                } else {
                    ""
                },
                metric
            );
            for (_, s) in &row.filters {
                print!(" {:>11.4}", get(s));
            }
            println!();
        }
    }
    println!();
    for row in rows {
        let raw = row.of("Original");
        let of_raw = |name: &str| {
            let (mean, max) = row.of_raw(name);
            format!("{name} mean {:.0}%, max {:.0}%", 100.0 * mean, 100.0 * max)
        };
        let best_max = |filters: &[(&'static str, Stats)]| {
            filters
                .iter()
                .min_by(|a, b| a.1.max_m.total_cmp(&b.1.max_m))
                .map(|(n, _)| *n)
                .unwrap_or("-")
        };
        let paper = &row.filters[1..6];
        println!(
            "{} ({} observations), of raw (targets: mean <= {:.0}%, max <= {:.0}%): {}; {}; {}; lowest max error of the paper's five: {}, of all seven: {}",
            row.scenario,
            row.observations,
            100.0 * MEAN_TARGET,
            100.0 * MAX_TARGET,
            of_raw("DAC-KF"),
            of_raw("DAC-CV"),
            of_raw("DAC-IMM"),
            best_max(paper),
            best_max(&row.filters[1..]),
        );
        let [north, east] = row.raw_offset_ne_m;
        println!(
            "  raw observations: mean offset {:.4} m (north {north:.4}, east {east:.4}), rms scatter around it {:.4} m, of it white {:.4} m",
            north.hypot(east),
            row.raw_scatter_m,
            row.raw_white_m
        );
        if let Some(Floor { errors, stats }) = row.per_run_floor {
            println!(
                "  per-run errors alone ({errors}): mean {:.4} m = {:.0}% of raw, max {:.4} m = {:.0}% of raw",
                stats.mean_m,
                100.0 * stats.mean_m / raw.mean_m,
                stats.max_m,
                100.0 * stats.max_m / raw.max_m
            );
        }
        let h = row.hindsight;
        println!(
            "  every filter tuned on this scenario's own truth (hindsight): lowest mean {:.4} m = {:.0}% of raw ({}), lowest max {:.4} m = {:.0}% of raw ({})",
            h.mean_m,
            100.0 * h.mean_m / raw.mean_m,
            h.mean_by,
            h.max_m,
            100.0 * h.max_m / raw.max_m,
            h.max_by
        );
    }
    let meeting = |row: &Row| {
        let names: Vec<&str> = names[1..]
            .iter()
            .copied()
            .filter(|name| {
                let (mean, max) = row.of_raw(name);
                mean <= MEAN_TARGET && max <= MAX_TARGET
            })
            .collect();
        if names.is_empty() {
            "no filter".to_owned()
        } else {
            names.join(", ")
        }
    };
    let met: Vec<String> = rows
        .iter()
        .map(|row| format!("{} {}", row.scenario, meeting(row)))
        .collect();
    println!("Both targets met: {}", met.join("; "));
    println!("Tuned constants: {}\n", serde_json::to_string(&e.filters)?);
    Ok(())
}

/// The two measurement-level tables, and with `rendered_dir` (the folder of the scenario
/// files) the two rendered ones.
pub fn run(out: &Path, rendered_dir: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let rendered_scenarios = rendered_dir.map(RenderedScenarios::load).transpose()?;
    std::fs::create_dir_all(out)?;
    let measured = |source, sensors| evaluate(source, &measured_data(sensors), out);
    // Independent evaluations on threads of their own: the rendering, where it is asked for,
    // is most of the work, and it spreads over however many cores there are.
    let evaluations = std::thread::scope(|scope| {
        let variant =
            scope.spawn(|| measured(Source::Rangefinder, Sensors::default().with_rangefinder()));
        let rendered_handles = rendered_scenarios.map(|scenarios| {
            let precise = scenarios.with_rtk_and_rangefinder();
            [
                (Source::Rendered, scenarios),
                (Source::RenderedRtk, precise),
            ]
            .map(|(source, scenarios)| {
                scope.spawn(move || evaluate(source, &rendered_data(&scenarios)?, out))
            })
        });
        let paper = measured(Source::Barometer, Sensors::default());
        let join = |handle: std::thread::ScopedJoinHandle<'_, _>| {
            handle
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
        };
        let mut all = vec![paper, join(variant)];
        all.extend(rendered_handles.into_iter().flatten().map(join));
        all.into_iter().collect::<anyhow::Result<Vec<_>>>()
    })?;
    if json {
        let by_source: serde_json::Map<String, serde_json::Value> = evaluations
            .iter()
            .map(|e| Ok((e.source.key().to_owned(), serde_json::to_value(e)?)))
            .collect::<serde_json::Result<_>>()?;
        println!("{}", serde_json::to_string_pretty(&by_source)?);
        return Ok(());
    }
    evaluations.iter().try_for_each(print_evaluation)
}

#[cfg(test)]
mod tests {
    use rand_distr::{Distribution, Normal};

    use super::*;

    /// Observations of a target at the origin, off by `error(k)` north.
    fn off_by(error: impl Fn(usize) -> f64) -> Vec<Simulated> {
        (0..4000)
            .map(|k| Simulated {
                observation: trackdrop_fusion::Observation {
                    stamp_ns: k as u64 * 66_000_000,
                    point_ned_m: Vector3::new(error(k), 0.0, 0.0),
                    camera_ned_m: None,
                    features: Features::default(),
                },
                truth_ned_m: Vector3::zeros(),
                truth_velocity_ned_m_s: Vector3::zeros(),
                error_m: error(k).abs(),
            })
            .collect()
    }

    #[test]
    fn the_white_part_of_the_scatter_is_what_changes_between_observations() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise: Vec<f64> = Normal::new(0.0, 0.3)
            .unwrap()
            .sample_iter(&mut rng)
            .take(4000)
            .collect();

        let (offset, scatter, white) = offset_and_scatter(&off_by(|k| 0.5 + noise[k]));
        assert!(
            (offset[0] - 0.5).abs() < 0.02 && offset[1] == 0.0,
            "{offset:?}"
        );
        assert!((scatter - 0.3).abs() < 0.02 && (white - 0.3).abs() < 0.02);

        // A slow drift of the same size (four whole periods of a sine of rms 0.3 m): all
        // scatter, hardly any of it white.
        let (offset, scatter, white) = offset_and_scatter(&off_by(|k| {
            0.3 * 2f64.sqrt() * (std::f64::consts::TAU * k as f64 / 1000.0).sin()
        }));
        assert!(offset[0].abs() < 1e-9, "{offset:?}");
        assert!((scatter - 0.3).abs() < 1e-6, "{scatter}");
        // Successive values differ by 2 A sin(pi / 1000) cos(..), A = 0.3 sqrt 2.
        let expected = 0.3 * 2f64.sqrt() * (std::f64::consts::PI / 1000.0).sin();
        assert!((white - expected).abs() < 1e-6, "{white} {expected}");
    }
}
