//! `trackdrop eval fusion`: the paper's 5.1 protocol on the measurement-level simulator. Fit the
//! error model on static-target runs over the envelope of Tab. 2 (80 m, 0-5 m/s, gimbal
//! 0-0.5 rad/s, 10-20 Hz), then run the five filters on three moving-target scenarios with
//! identical inputs and report Tab. 3's mean, max and variance of the position error.

use std::path::Path;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use trackdrop_fusion::baselines::{AukfConfig, EkfConfig};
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

/// Static targets seen over the whole envelope, one run per target: the training set of the
/// error model and of every filter's free constants.
fn training_set(seed: u64) -> Vec<Vec<Simulated>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut all = Vec::new();
    for run in 0..60 {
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
        let target = TargetMotion::Stopped {
            at_ned_m: ahead + side,
        };
        let mut sim = ObservationSim::new(Sensors::default(), seed * 1000 + run);
        all.push(sim.run(&p, &target, 10.0, rng.gen_range(10.0..20.0)));
    }
    all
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

/// A filter's primary track: (estimate, truth) at each observation, once there is a primary.
type FilteredTrack = Vec<(Vector3<f64>, Vector3<f64>)>;

/// The primary track's position at each observation, once there is one, with its truth.
fn filtered_track(spec: FilterSpec, observations: &[Simulated]) -> FilteredTrack {
    let mut tracker = Tracker::new(TrackerConfig::default(), spec);
    let mut track = Vec::new();
    for s in observations {
        tracker.observe(&s.observation);
        tracker.maintain(s.observation.stamp_ns);
        if let Some(primary) = tracker.primary(s.observation.stamp_ns) {
            let estimate = primary.filter.predicted_at(s.observation.stamp_ns);
            track.push((estimate, s.truth_ned_m));
        }
    }
    track
}

/// Errors of a filtered track against the truth.
fn track_errors(track: &FilteredTrack) -> Vec<f64> {
    track
        .iter()
        .map(|(estimate, truth)| (estimate - truth).xy().norm())
        .collect()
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
        points: track.iter().map(|(estimate, _)| ne(estimate)).collect(),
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

/// The training set's score of a filter: mean plus max error over all static runs.
fn training_score(spec: FilterSpec, runs: &[Vec<Simulated>]) -> f64 {
    let errors: Vec<f64> = runs
        .iter()
        .flat_map(|run| track_errors(&filtered_track(spec, run)))
        .collect();
    let s = stats(&errors);
    s.mean_m + s.max_m
}

/// The spec among `candidates` that scores best on the training set.
fn tuned(candidates: impl Iterator<Item = FilterSpec>, runs: &[Vec<Simulated>]) -> FilterSpec {
    candidates
        .map(|spec| (training_score(spec, runs), spec))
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
}

/// Every filter's free constants, tuned on the same static training runs by a small grid on
/// mean + max error, so that the comparison is between models, not between tunings.
fn tuned_filters(
    model: ErrorModel,
    measurement_m2: f64,
    training: &[Vec<Simulated>],
) -> [FilterSpec; 5] {
    let process = [0.003, 0.01, 0.03, 0.1];
    let accelerations = [0.1, 0.5, 2.0];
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
    ]
}

pub fn run(out: &Path, json: bool) -> anyhow::Result<()> {
    let training = training_set(7);
    let samples: Vec<_> = training
        .iter()
        .flatten()
        .map(|s| (s.observation.features, s.error_m))
        .collect();
    let (model, quality) = ErrorModel::fit(ModelForm::Eq15, &samples)?;
    let deciles = decile_deviation(&model, &samples);
    let measurement_m2 =
        samples.iter().map(|(_, e)| e * e).sum::<f64>() / samples.len() as f64 / 2.0;
    let specs = tuned_filters(model, measurement_m2, &training);
    std::fs::create_dir_all(out)?;
    plot_error_model(out, &model, &samples)?;
    let mut rows = Vec::new();
    for scenario in scenarios() {
        let observations = ObservationSim::new(Sensors::default(), scenario.seed).run(
            &scenario.platform,
            &scenario.target,
            40.0,
            15.0,
        );
        let mut filters = vec![(
            "Original",
            stats(&observations.iter().map(|s| s.error_m).collect::<Vec<_>>()),
        )];
        let tracks: Vec<_> = specs
            .iter()
            .map(|spec| (spec.name(), filtered_track(*spec, &observations)))
            .collect();
        for (name, track) in &tracks {
            filters.push((*name, stats(&track_errors(track))));
        }
        plot_tracks(out, scenario.name, &observations, &tracks)?;
        rows.push(Row {
            scenario: scenario.name,
            observations: observations.len(),
            filters,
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
        let dac = row
            .filters
            .iter()
            .find(|(n, _)| *n == "DAC-KF")
            .map(|(_, s)| *s)
            .expect("DAC-KF runs");
        let best_max = row.filters[1..]
            .iter()
            .min_by(|a, b| a.1.max_m.total_cmp(&b.1.max_m))
            .map(|(n, _)| *n)
            .unwrap_or("-");
        println!(
            "{} ({} observations): DAC-KF mean {:.0}% of raw (target <= 40%), max {:.0}% of raw (target <= 45%); lowest max error: {best_max}",
            row.scenario,
            row.observations,
            100.0 * dac.mean_m / raw.mean_m,
            100.0 * dac.max_m / raw.max_m
        );
    }
    println!("\nTuned constants: {}", serde_json::to_string(&specs)?);
    Ok(())
}
