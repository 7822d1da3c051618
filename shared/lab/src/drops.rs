//! `eval drops`: a Monte Carlo of whole engagements (`campaign.rs`) of one scenario, over the
//! cores: CEP50, R95, the planner's prediction beside them, refusals, and a scatter plot.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;
use trackdrop_render::SimCamera;
use trackdrop_sim::scenario::Scenario;

use crate::campaign::{engagement, Campaign, Options};
use crate::inputs::InputErrors;
use crate::outcomes::{Outcomes, Summary};
use crate::parallel::map_runs;
use crate::plot::{create_folder, line_chart, Series};
use crate::sensing::Frames;
use crate::LabError;

/// The report of `eval drops`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DropsReport {
    pub scenario: String,
    /// The seed of the first run; run `i` has `seed + i`.
    pub seed: u64,
    pub runs: u64,
    pub inputs: InputErrors,
    pub frames: Frames,
    /// The fusion's filter, by name.
    pub filter: &'static str,
    /// The threads the runs were spread over; the figures do not depend on it.
    pub threads: usize,
    /// The planner's, which scales its prediction's main term (the target fit's spread).
    pub fit_variance_inflation: f64,
    #[serde(flatten)]
    pub summary: Summary,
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
        Some(scatter_plot(&scenario.name, outcomes.impacts(), out)?)
    };
    Ok(DropsReport {
        scenario: scenario.name.clone(),
        seed: scenario.seed,
        runs,
        inputs: options.inputs,
        frames: options.frames,
        threads: options.threads.count(),
        filter: options.fusion.filter.name(),
        fit_variance_inflation: options.planner.fit_variance_inflation,
        summary: outcomes.summary(),
        wall_s,
        plot,
    })
}

/// What each error source costs through the whole pipeline: `evaluate` of the same seeds with
/// the oracle's inputs, each realistic source alone, and all of them.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Breakdown {
    pub rows: Vec<DropsReport>,
}

pub fn breakdown(
    scenario: &Scenario,
    runs: u64,
    options: &Options,
    out: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<Breakdown, LabError> {
    let rows = InputErrors::breakdown()
        .into_iter()
        .map(|inputs| {
            let options = Options {
                inputs,
                ..options.clone()
            };
            evaluate(scenario, runs, &options, out, progress)
        })
        .collect::<Result<_, _>>()?;
    Ok(Breakdown { rows })
}

impl fmt::Display for Breakdown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let oracle = self.rows.first().and_then(|r| r.summary.spread);
        writeln!(
            f,
            "{:<20} {:>9} {:>8} {:>8} {:>8} {:>13}",
            "inputs", "released", "CEP50", "R95", "max", "CEP50 - oracle"
        )?;
        for r in &self.rows {
            let metres = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.3}"));
            let d = r.summary.spread.map(|s| s.dispersion);
            let over = d.zip(oracle).map(|(d, o)| d.cep50_m - o.dispersion.cep50_m);
            writeln!(
                f,
                "{:<20} {:>5}/{:<3} {:>8} {:>8} {:>8} {:>13}",
                r.inputs.name,
                r.summary.released,
                r.runs,
                metres(d.map(|d| d.cep50_m)),
                metres(d.map(|d| d.r95_m)),
                metres(r.summary.spread.map(|s| s.max_m)),
                over.map_or("-".to_owned(), |v| format!("{v:+.3}"))
            )?;
        }
        let wall: f64 = self.rows.iter().map(|r| r.wall_s).sum();
        writeln!(f, "wall {wall:.1} s")
    }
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
        writeln!(f, "fusion            {}", self.filter)?;
        writeln!(
            f,
            "released          {} ({} runs without a release)",
            self.summary.released,
            self.runs - self.summary.released as u64
        )?;
        if let Some(spread) = &self.summary.spread {
            write!(f, "{spread}")?;
            if let Some(p) = self.summary.predicted {
                let d = &spread.dispersion;
                writeln!(
                    f,
                    "predicted         CEP50 {:.3} m, R95 {:.3} m (the planner's at release, medians); achieved/predicted {:.2} and {:.2}",
                    p.cep50_m,
                    p.r95_m,
                    d.cep50_m / p.cep50_m,
                    d.r95_m / p.r95_m
                )?;
                if let Some((lo, hi)) = self.summary.cep50_ratio_interval {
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
        for (why, count) in &self.summary.refusals {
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
    use trackdrop_planning::decision::PlannerConfig;

    use super::*;
    use crate::campaign::{Fusion, Options};
    use crate::parallel::Threads;
    use crate::sensing::tests::drop_20m;
    use crate::sensing::Frames;

    #[test]
    fn a_campaign_of_no_runs_is_refused() {
        let scenario = drop_20m();
        let out = tempfile::tempdir().unwrap();
        let options = Options {
            planner: PlannerConfig::default(),
            fusion: Fusion::default(),
            inputs: InputErrors::REALISTIC,
            frames: Frames::AroundPatches,
            threads: Threads::ONE,
        };
        let error = evaluate(&scenario, 0, &options, out.path(), &|| {}).unwrap_err();
        assert!(matches!(error, LabError::NoRuns), "{error}");
    }
}
