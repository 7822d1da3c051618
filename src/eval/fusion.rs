//! `trackdrop eval fusion`: the paper's 5.1 protocol on the measurement-level simulator. Fit the
//! error model on static-target runs over the envelope of Tab. 2 (80 m, 0-5 m/s, gimbal
//! 0-0.5 rad/s, 10-20 Hz), tune every filter's free constants on those and on moving-target
//! runs, then run the five filters and our two variants (DAC-CV, DAC-IMM) on three
//! moving-target scenarios with identical inputs and report Tab. 3's mean, max and variance of
//! the position error, beside the floor that the per-run sensor errors set for any filter.

use std::path::Path;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use trackdrop_fusion::baselines::{AukfConfig, EkfConfig};
use trackdrop_fusion::dac_cv::DacCvConfig;
use trackdrop_fusion::dac_imm::DacImmConfig;
use trackdrop_fusion::error_model::{ErrorModel, Features, ModelForm};
use trackdrop_fusion::filter::AdaptiveNoise;
use trackdrop_fusion::tracker::{Tracker, TrackerConfig};
use trackdrop_fusion::{FilterSpec, TargetFilter};
use trackdrop_sim::observations::{ObservationSim, Platform, Sensors, Simulated};
use trackdrop_sim::target::TargetMotion;

use super::plot::{line_chart, Series};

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

/// Static targets seen over the whole envelope, one run per target: the paper's training set,
/// on which the error model is fitted.
fn static_set(seed: u64) -> Vec<Vec<Simulated>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..60)
        .map(|run| {
            let (p, at_ned_m) = random_platform(&mut rng);
            let target = TargetMotion::Stopped { at_ned_m };
            let mut sim = ObservationSim::new(Sensors::default(), seed * 1000 + run);
            sim.run(&p, &target, 10.0, rng.gen_range(10.0..20.0))
        })
        .collect()
}

/// Moving targets of every kind the scenarios have (straight, weaving, turning), with their
/// own seeds and parameters drawn anew: with the static runs, the set every filter's free
/// constants are tuned on. Tuning on static targets alone favours process noise that is too
/// low for a target that manoeuvres.
fn moving_set(seed: u64) -> Vec<Vec<Simulated>> {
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
            let mut sim = ObservationSim::new(Sensors::default(), seed * 1000 + run);
            sim.run(&p, &target, 20.0, rng.gen_range(10.0..20.0))
        })
        .collect()
}

/// The sensors' errors that stay the same over a run (the barometer's bias, the GPS latency at
/// constant speed), without the ones that change from observation to observation: what a filter
/// of these observations cannot average away. The same seed draws the same bias.
fn per_run_errors_only() -> Sensors {
    Sensors {
        timing_sigma_s: 0.0,
        pixel_sigma_px: 0.0,
        gps_sigma_m: 0.0,
        attitude_sigma_rad: 0.0,
        gimbal_sigma_rad: 0.0,
        ..Sensors::default()
    }
}

struct Scenario {
    name: &'static str,
    platform: Platform,
    target: TargetMotion,
    seed: u64,
}

fn scenarios() -> Vec<Scenario> {
    vec![
        Scenario {
            name: "Test1",
            platform: platform(Vector3::new(-30.0, 0.0, 0.0), 2.0, 0.0, 0.15, 0.3),
            target: TargetMotion::ConstantVelocity {
                start_ned_m: Vector3::new(0.0, 5.0, 0.0),
                velocity_ned_m_s: Vector3::new(1.5, 0.5, 0.0),
            },
            seed: 101,
        },
        Scenario {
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
        Scenario {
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
        &out.join("fusion-error-model.svg"),
        "Fig. 3: estimated and true observation error (static targets, 80 m)",
        ("observation", "error m"),
        &series,
        0,
        false,
    )
}

/// Fig. 4: the truth, the raw observations and each filter's primary track on the ground.
fn plot_tracks(
    out: &Path,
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
        &out.join(format!("fusion-{}-tracks.svg", scenario.to_lowercase())),
        &format!("Fig. 4: {scenario}, the target's track by each filter"),
        ("east m", "north m"),
        &series,
        0,
        true,
    )
}

/// Fig. 5 (ours): each observation's error, the same observation's error with only the per-run
/// sensor errors, and the error of a few filters, over the run: where the filters sit on that
/// floor, no filter of these observations can do better. The two runs share their seed, so
/// their observations pair up by number unless a geolocation is refused in one and not the
/// other (rare; the floor's statistics do not depend on the pairing).
fn plot_errors(
    out: &Path,
    scenario: &str,
    observations: &[Simulated],
    per_run_only: &[Simulated],
    tracks: &[(&str, FilteredTrack)],
) -> anyhow::Result<()> {
    let raw = |set: &[Simulated]| -> Vec<(f64, f64)> {
        (0..)
            .zip(set)
            .map(|(k, s)| (f64::from(k), s.error_m))
            .collect()
    };
    let mut series = vec![
        Series {
            name: "observation error",
            points: raw(observations),
            dots: true,
        },
        Series {
            name: "per-run errors only (barometer bias, GPS latency)",
            points: raw(per_run_only),
            dots: false,
        },
    ];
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
        &out.join(format!("fusion-{}-errors.svg", scenario.to_lowercase())),
        &format!("Fig. 5: {scenario}, position error per observation"),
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
    scenario: &'static str,
    observations: usize,
    filters: Vec<(&'static str, Stats)>,
    /// The raw error with only the per-run sensor errors: the floor for any filter.
    per_run_floor: Stats,
}

/// Every filter's free constants, tuned on the same training runs (static and moving) by a
/// small grid on mean + max error, so that the comparison is between models, not tunings.
fn tuned_filters(model: ErrorModel, measurement_m2: f64, training: &RunSets) -> [FilterSpec; 7] {
    let process = [0.003, 0.01, 0.03, 0.1, 0.3];
    let accelerations = [0.1, 0.5, 2.0, 5.0];
    [
        tuned(
            process.iter().map(|&q| FilterSpec::Kf {
                measurement_m2,
                process_m2: q,
            }),
            training,
        ),
        tuned(
            accelerations.iter().map(|&a| {
                FilterSpec::Aukf(AukfConfig {
                    initial_measurement_m2: measurement_m2,
                    acceleration_psd: a,
                    ..Default::default()
                })
            }),
            training,
        ),
        tuned(
            [0.003, 0.005, 0.01].iter().flat_map(|&sigma| {
                accelerations.map(|a| {
                    FilterSpec::Ekf(EkfConfig {
                        los_sigma_rad: sigma,
                        acceleration_psd: a,
                    })
                })
            }),
            training,
        ),
        tuned(
            process.iter().map(|&q| FilterSpec::ImprovedKf {
                sigma_at_reference_m: measurement_m2.sqrt() * 100.0 / HEIGHT_M,
                reference_range_m: 100.0,
                process_m2: q,
            }),
            training,
        ),
        tuned(
            [0.2, 0.5, 1.0, 2.0].iter().flat_map(|&lambda1_m2| {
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
            }),
            training,
        ),
        tuned(
            [0.5, 1.0, 2.0].iter().flat_map(|&measurement_scale| {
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
            }),
            training,
        ),
        tuned(
            [1.0, 2.0].iter().flat_map(|&measurement_scale| {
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
            }),
            training,
        ),
    ]
}

pub fn run(out: &Path, json: bool) -> anyhow::Result<()> {
    let training = static_set(7);
    let samples: Vec<_> = training
        .iter()
        .flatten()
        .map(|s| (s.observation.features, s.error_m))
        .collect();
    let (model, quality) = ErrorModel::fit(ModelForm::Eq15, &samples)?;
    let deciles = decile_deviation(&model, &samples);
    let measurement_m2 =
        samples.iter().map(|(_, e)| e * e).sum::<f64>() / samples.len() as f64 / 2.0;
    let moving = moving_set(8);
    let specs = tuned_filters(model, measurement_m2, &[&training, &moving]);
    std::fs::create_dir_all(out)?;
    plot_error_model(out, &model, &samples)?;
    let mut rows = Vec::new();
    for scenario in scenarios() {
        let observe = |sensors| {
            ObservationSim::new(sensors, scenario.seed).run(
                &scenario.platform,
                &scenario.target,
                40.0,
                15.0,
            )
        };
        let observations = observe(Sensors::default());
        let raw_errors = |observations: &[Simulated]| {
            stats(&observations.iter().map(|s| s.error_m).collect::<Vec<_>>())
        };
        let per_run_only = observe(per_run_errors_only());
        let per_run_floor = raw_errors(&per_run_only);
        let mut filters = vec![("Original", raw_errors(&observations))];
        let tracks: Vec<_> = specs
            .iter()
            .map(|spec| (spec.name(), filtered_track(*spec, &observations)))
            .collect();
        for (name, track) in &tracks {
            filters.push((*name, stats(&track_errors(track))));
        }
        plot_tracks(out, scenario.name, &observations, &tracks)?;
        plot_errors(out, scenario.name, &observations, &per_run_only, &tracks)?;
        rows.push(Row {
            scenario: scenario.name,
            observations: observations.len(),
            filters,
            per_run_floor,
        });
    }
    if json {
        let out = serde_json::json!({
            "error_model": { "model": model, "quality": quality, "decile_deviation": deciles },
            "filters": specs,
            "scenarios": rows,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    let [a1, a2, a4, a5] = model.coefficients;
    println!("Error model (eq 15 form) fitted on {} static-target observations at {HEIGHT_M} m, 0-5 m/s, gimbal 0-0.5 rad/s, 10-20 Hz:", quality.samples);
    println!(
        "  A'1 = {a1:.4}, A'2 = {a2:.4}, A4 = {a4:.4}, A5 = {a5:.4}; R^2 = {:.3}",
        quality.r_squared
    );
    println!(
        "  mean |E^ - E| / E: {:.1}% per observation, {:.1}% per decile of E^ (paper 9.47%, target <= 10%)\n",
        quality.mean_relative_deviation * 100.0,
        deciles * 100.0
    );
    let names: Vec<&str> = rows[0].filters.iter().map(|(n, _)| *n).collect();
    print!("{:<9} {:<11}", "Scenario", "Metrics");
    for n in &names {
        print!(" {n:>11}");
    }
    println!();
    for row in &rows {
        for (metric, get) in [
            ("Mean error", (|s: &Stats| s.mean_m) as fn(&Stats) -> f64),
            ("Max error", |s| s.max_m),
            ("Var error", |s| s.var_m2),
        ] {
            print!(
                "{:<9} {:<11}",
                if metric == "Mean error" {
                    row.scenario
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
    for row in &rows {
        let raw = row.filters[0].1;
        let of_raw = |name: &str| {
            let s = row
                .filters
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, s)| *s)
                .expect("every filter runs");
            format!(
                "{name} mean {:.0}%, max {:.0}%",
                100.0 * s.mean_m / raw.mean_m,
                100.0 * s.max_m / raw.max_m
            )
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
            "{} ({} observations), of raw (targets: mean <= 40%, max <= 45%): {}; {}; {}; lowest max error of the paper's five: {}, of all seven: {}",
            row.scenario,
            row.observations,
            of_raw("DAC-KF"),
            of_raw("DAC-CV"),
            of_raw("DAC-IMM"),
            best_max(paper),
            best_max(&row.filters[1..]),
        );
        println!(
            "  per-run errors alone (barometer bias, GPS latency): mean {:.4} m = {:.0}% of raw, max {:.4} m = {:.0}% of raw",
            row.per_run_floor.mean_m,
            100.0 * row.per_run_floor.mean_m / raw.mean_m,
            row.per_run_floor.max_m,
            100.0 * row.per_run_floor.max_m / raw.max_m
        );
    }
    println!("\nTuned constants: {}", serde_json::to_string(&specs)?);
    Ok(())
}
