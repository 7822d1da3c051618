//! Fig. 3, 4 and 5 as SVG.

use std::path::Path;

use nalgebra::Vector3;
use trackdrop_fusion::error_model::{ErrorModel, Features};
use trackdrop_sim::observations::Simulated;

use crate::plot::{line_chart, Series};
use crate::LabError;

use super::data::*;
use super::filters::Filters;
use super::scoring::*;

/// Fig. 3: the model's estimated error beside the true error, observation by observation, on
/// the first static runs of the training set.
pub(super) fn plot_error_model(
    out: &Path,
    source: Source,
    model: &ErrorModel,
    samples: &[(Features, f64)],
) -> Result<(), LabError> {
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
pub(super) fn plot_tracks(
    out: &Path,
    source: Source,
    scenario: &str,
    observations: &[Simulated],
    tracks: &Filters<(&'static str, FilteredTrack)>,
) -> Result<(), LabError> {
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
    series.extend(tracks.all().into_iter().map(|(name, track)| Series {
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
pub(super) fn plot_errors(
    out: &Path,
    source: Source,
    scenario: &str,
    observations: &[Simulated],
    per_run_only: Option<&PerRunOnly>,
    tracks: &Filters<(&'static str, FilteredTrack)>,
) -> Result<(), LabError> {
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
    series.extend(
        [&tracks.ekf, &tracks.dac_kf, &tracks.dac_imm]
            .into_iter()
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
