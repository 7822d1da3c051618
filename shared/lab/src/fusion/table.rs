//! Tab. 3 as printed: each scenario's row, the targets, and the lines under the table.

use std::fmt;

use serde::Serialize;

use super::filters::Filters;
use super::scoring::*;
use super::tuning::*;
use super::*;

/// A filter's name and its errors on one scenario.
pub type Scored = (&'static str, Stats);

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub scenario: String,
    pub observations: usize,
    /// The raw observations' errors, the table's "Original".
    pub raw: Stats,
    pub filters: Filters<Scored>,
    /// The raw error with only the per-run sensor errors: the floor for any filter.
    pub per_run_floor: Option<Floor>,
    /// The raw errors' mean (north, east), their rms scatter around it, and the part of the
    /// scatter that changes from one observation to the next (an estimate, which can come out
    /// a little above the scatter): what a filter can average away is at most that white part.
    pub raw_offset_ne_m: [f64; 2],
    pub raw_scatter_m: f64,
    pub raw_white_m: f64,
    /// Every filter tuned on this scenario's own truth: the most these models do here,
    /// whatever the training.
    pub hindsight: Hindsight,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Floor {
    pub errors: &'static str,
    pub stats: Stats,
}

pub const MEAN_TARGET: f64 = 0.40;
pub const MAX_TARGET: f64 = 0.45;

impl Row {
    /// A filter's mean and max error as fractions of the raw observations'.
    fn of_raw(&self, (_, s): &Scored) -> (f64, f64) {
        (s.mean_m / self.raw.mean_m, s.max_m / self.raw.max_m)
    }

    /// The filters that meet both targets here.
    pub fn meeting_targets(&self) -> Vec<&'static str> {
        self.filters
            .all()
            .into_iter()
            .filter(|scored| {
                let (mean, max) = self.of_raw(scored);
                mean <= MEAN_TARGET && max <= MAX_TARGET
            })
            .map(|(name, _)| *name)
            .collect()
    }
}

impl fmt::Display for Evaluation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_model(f, self)?;
        write_table(f, &self.scenarios)?;
        for row in &self.scenarios {
            write_notes(f, row)?;
        }
        write_targets(f, self)
    }
}

fn write_targets(f: &mut fmt::Formatter<'_>, e: &Evaluation) -> fmt::Result {
    let met: Vec<String> = e
        .scenarios
        .iter()
        .map(|row| {
            let names = row.meeting_targets();
            let names = if names.is_empty() {
                "no filter".to_owned()
            } else {
                names.join(", ")
            };
            format!("{} {names}", row.scenario)
        })
        .collect();
    writeln!(f, "Both targets met: {}", met.join("; "))?;
    let tuned = serde_json::to_string(&e.filters.all()).map_err(|_| fmt::Error)?;
    writeln!(f, "Tuned constants: {tuned}\n")
}

fn write_model(f: &mut fmt::Formatter<'_>, e: &Evaluation) -> fmt::Result {
    let [a1, a2, a4, a5] = e.error_model.coefficients;
    writeln!(f, "Tab. 3, {}.", e.source.describe())?;
    writeln!(
        f,
        "Error model (eq 15 form) fitted on {} observations of {}:",
        e.quality.samples, e.training
    )?;
    writeln!(
        f,
        "  A'1 = {a1:.4}, A'2 = {a2:.4}, A4 = {a4:.4}, A5 = {a5:.4}; R^2 = {:.3}",
        e.quality.r_squared
    )?;
    writeln!(
        f,
        "  mean |E^ - E| / E: {:.1}% per observation, {:.1}% per decile of E^ (paper 9.47%, target <= 10%)\n",
        e.quality.mean_relative_deviation * 100.0,
        e.decile_deviation * 100.0
    )
}

fn write_table(f: &mut fmt::Formatter<'_>, rows: &[Row]) -> fmt::Result {
    write!(f, "{:<9} {:<11} {:>11}", "Scenario", "Metrics", "Original")?;
    for (name, _) in rows[0].filters.all() {
        write!(f, " {name:>11}")?;
    }
    writeln!(f)?;
    for row in rows {
        for (metric, get) in [
            ("Mean error", (|s: &Stats| s.mean_m) as fn(&Stats) -> f64),
            ("Max error", |s| s.max_m),
            ("Var error", |s| s.var_m2),
        ] {
            let scenario = if metric == "Mean error" {
                row.scenario.as_str()
            } else {
                ""
            };
            write!(f, "{scenario:<9} {metric:<11} {:>11.4}", get(&row.raw))?;
            for (_, s) in row.filters.all() {
                write!(f, " {:>11.4}", get(s))?;
            }
            writeln!(f)?;
        }
    }
    writeln!(f)
}

/// The lines under the table for one scenario: the variants against the raw errors, the
/// floors and the hindsight bound.
fn write_notes(f: &mut fmt::Formatter<'_>, row: &Row) -> fmt::Result {
    let raw = row.raw;
    let of_raw = |scored: &Scored| {
        let (mean, max) = row.of_raw(scored);
        format!(
            "{} mean {:.0}%, max {:.0}%",
            scored.0,
            100.0 * mean,
            100.0 * max
        )
    };
    let best_max = |filters: &[&Scored]| {
        filters
            .iter()
            .min_by(|a, b| a.1.max_m.total_cmp(&b.1.max_m))
            .map(|(n, _)| *n)
            .unwrap_or("-")
    };
    writeln!(
        f,
        "{} ({} observations), of raw (targets: mean <= {:.0}%, max <= {:.0}%): {}; {}; {}; lowest max error of the paper's five: {}, of all seven: {}",
        row.scenario,
        row.observations,
        100.0 * MEAN_TARGET,
        100.0 * MAX_TARGET,
        of_raw(&row.filters.dac_kf),
        of_raw(&row.filters.dac_cv),
        of_raw(&row.filters.dac_imm),
        best_max(&row.filters.paper()),
        best_max(&row.filters.all()),
    )?;
    let [north, east] = row.raw_offset_ne_m;
    writeln!(
        f,
        "  raw observations: mean offset {:.4} m (north {north:.4}, east {east:.4}), rms scatter around it {:.4} m, of it white {:.4} m",
        north.hypot(east),
        row.raw_scatter_m,
        row.raw_white_m
    )?;
    if let Some(Floor { errors, stats }) = row.per_run_floor {
        writeln!(
        f,
            "  per-run errors alone ({errors}): mean {:.4} m = {:.0}% of raw, max {:.4} m = {:.0}% of raw",
            stats.mean_m,
            100.0 * stats.mean_m / raw.mean_m,
            stats.max_m,
            100.0 * stats.max_m / raw.max_m
        )?;
    }
    let h = row.hindsight;
    writeln!(
        f,
        "  every filter tuned on this scenario's own truth (hindsight): lowest mean {:.4} m = {:.0}% of raw ({}), lowest max {:.4} m = {:.0}% of raw ({})",
        h.mean_m,
        100.0 * h.mean_m / raw.mean_m,
        h.mean_by,
        h.max_m,
        100.0 * h.max_m / raw.max_m,
        h.max_by
    )
}
