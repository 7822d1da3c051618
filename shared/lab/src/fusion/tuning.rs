//! Every filter's free constants tuned by a grid on the training runs, and, in hindsight, on
//! each scenario's own truth.

use serde::Serialize;
use trackdrop_fusion::baselines::{AukfConfig, EkfConfig};
use trackdrop_fusion::dac_cv::DacCvConfig;
use trackdrop_fusion::dac_imm::DacImmConfig;
use trackdrop_fusion::error_model::ErrorModel;
use trackdrop_fusion::filter::AdaptiveNoise;
use trackdrop_fusion::FilterSpec;
use trackdrop_sim::observations::Simulated;

use super::data::*;
use super::filters::Filters;
use super::scoring::*;

/// Sets of training runs that count the same in the tuning, however many runs each holds.
pub(super) type RunSets<'a> = [&'a [Vec<Simulated>]];

/// A filter's training score: its mean plus max error per run, averaged over each set's runs
/// (the max of all runs at once would let one unlucky run decide the tuning), then over the
/// sets (so that 60 static runs do not outvote 30 moving ones).
pub(super) fn training_score(spec: FilterSpec, sets: &RunSets) -> f64 {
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
pub(super) fn tuned(candidates: impl Iterator<Item = FilterSpec>, sets: &RunSets) -> FilterSpec {
    candidates
        .map(|spec| (training_score(spec, sets), spec))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, spec)| spec)
        .expect("at least one candidate")
}

/// The best that any filter of the table does on one scenario when tuned on that scenario's
/// own truth: over every filter's tuning grid, DAC-CV's widened to more acceleration noises and
/// measurement scales, the lowest mean error and the lowest max error, and whose they are.
/// Tuned on other runs no filter of these models does better, so where this misses a target,
/// none of them can meet it there.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Hindsight {
    pub mean_m: f64,
    pub mean_by: &'static str,
    pub max_m: f64,
    pub max_by: &'static str,
}

pub(super) fn hindsight(
    grids: &Filters<Vec<FilterSpec>>,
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
        .all()
        .into_iter()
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
pub(super) fn tuned_filters(
    grids: &Filters<Vec<FilterSpec>>,
    training: &RunSets,
) -> Filters<FilterSpec> {
    grids.map(|grid| tuned(grid.iter().copied(), training))
}

/// The candidates each filter is tuned over, in the table's order.
pub(super) fn candidate_grids(model: ErrorModel, measurement_m2: f64) -> Filters<Vec<FilterSpec>> {
    let process = [0.003, 0.01, 0.03, 0.1, 0.3];
    let accelerations = [0.1, 0.5, 2.0, 5.0];
    let [kf, aukf, ekf, improved_kf, dac_kf, dac_cv, dac_imm] = [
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
        dac_imm_grid(model),
    ];
    Filters {
        kf,
        aukf,
        ekf,
        improved_kf,
        dac_kf,
        dac_cv,
        dac_imm,
    }
}

/// Our IMM variant's candidates: the measurement scale, the quiet and manoeuvre models'
/// acceleration noise, with and without the robust gate.
fn dac_imm_grid(model: ErrorModel) -> Vec<FilterSpec> {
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
        .collect()
}
