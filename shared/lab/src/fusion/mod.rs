//! `eval fusion`: the paper's 5.1 protocol on simulated observations. Fit the
//! error model on static-target runs over the envelope of Tab. 2 (80 m, 0-5 m/s, gimbal
//! 0-0.5 rad/s, 10-20 Hz), tune every filter's free constants on those and on moving-target
//! runs, then run the five filters and our two variants (DAC-CV, DAC-IMM) on three
//! moving-target scenarios with identical inputs and report Tab. 3's mean, max and variance of
//! the position error, beside the floor that the per-run sensor errors set for any filter. All
//! of it with the height from the barometer, as the paper, and from a rangefinder, the variant
//! that removes most of that floor; with `--rendered`, once more on the rendering simulator's
//! scenarios through the pipeline's sensing half.

mod data;
mod filters;
mod plots;
mod scoring;
mod table;
mod tuning;

use std::fmt;
use std::path::Path;

use serde::ser::SerializeMap;
use serde::Serialize;
use trackdrop_fusion::error_model::{ErrorModel, FitQuality, ModelForm};
use trackdrop_fusion::FilterSpec;
use trackdrop_sim::observations::{Sensors, Simulated};

use crate::plot::create_folder;
use crate::LabError;
use data::*;
use plots::*;
use scoring::*;
use tuning::*;

pub use data::{RenderedScenarios, Source};
pub use filters::Filters;
pub use scoring::Stats;
pub use table::{Floor, Row, Scored};
pub use tuning::Hindsight;

/// Tab. 3 and its figures from one source of observations.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    pub source: Source,
    /// What the error model was fitted on, for the table's heading.
    pub training: String,
    pub error_model: ErrorModel,
    pub quality: FitQuality,
    /// The model's mean relative deviation per decile of its estimate.
    pub decile_deviation: f64,
    /// Each filter as tuned on the training runs.
    pub filters: Filters<FilterSpec>,
    pub scenarios: Vec<Row>,
}

/// The report of `eval fusion`: one evaluation per source, the paper's (barometer) first.
#[derive(Debug, Clone)]
pub struct FusionReport {
    pub evaluations: Vec<Evaluation>,
}

/// As JSON, the evaluations by their source's key.
impl Serialize for FusionReport {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.evaluations.len()))?;
        for e in &self.evaluations {
            map.serialize_entry(e.source.key(), e)?;
        }
        map.end()
    }
}

impl fmt::Display for FusionReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.evaluations.iter().try_for_each(|e| write!(f, "{e}"))
    }
}

fn evaluate_source(source: Source, data: &Data, out: &Path) -> Result<Evaluation, LabError> {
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
        let tracks = filters.map(|spec| (spec.name(), filtered_track(*spec, observations)));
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
            raw: raw_errors(observations),
            filters: tracks.map(|(name, track)| (*name, stats(&track_errors(track)))),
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

/// The two measurement-level tables, and with `rendered` the two rendered ones; the figures
/// go into `out`.
pub fn evaluate(out: &Path, rendered: Option<RenderedScenarios>) -> Result<FusionReport, LabError> {
    create_folder(out)?;
    let measured = |source, sensors| evaluate_source(source, &measured_data(sensors), out);
    // Independent evaluations on threads of their own: the rendering, where it is asked for,
    // is most of the work, and it spreads over however many cores there are.
    let evaluations = std::thread::scope(|scope| {
        let variant =
            scope.spawn(|| measured(Source::Rangefinder, Sensors::default().with_rangefinder()));
        let rendered_handles = rendered.map(|scenarios| {
            let precise = scenarios.with_rtk_and_rangefinder();
            [
                (Source::Rendered, scenarios),
                (Source::RenderedRtk, precise),
            ]
            .map(|(source, scenarios)| {
                scope.spawn(move || evaluate_source(source, &rendered_data(&scenarios)?, out))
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
        all.into_iter().collect::<Result<Vec<_>, LabError>>()
    })?;
    Ok(FusionReport { evaluations })
}
