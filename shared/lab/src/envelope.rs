//! `eval envelope`: where the stack can be trusted. Whole engagements (as `eval drops` runs
//! them) over a grid of release heights, target motions and mean winds, each cell flown from
//! drop-20m's layout with its own fixed seeds, so that a change's effect shows cell by cell:
//! per cell the release rate, CEP50 and R95 of what landed, the planner's predicted ones
//! beside them (their ratio with its bootstrap interval), and why the runs that did not
//! release were refused.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;
use serde::Serialize;
use trackdrop_planning::decision::PlannerConfig;
use trackdrop_render::SimCamera;
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::target::TargetMotion;

use crate::campaign::{engagement, Campaign, Options};
use crate::drops::{CEP50_GOAL_M, R95_GOAL_M};
use crate::inputs::InputErrors;
use crate::outcomes::{Outcomes, Summary};
use crate::parallel::map_runs;
use crate::plot::{create_folder, heat_map, HeatCell};
use crate::sensing::Frames;
use crate::LabError;

/// Release heights above the ground (m).
pub const HEIGHTS_M: [f64; 4] = [15.0, 20.0, 30.0, 40.0];
/// Target speeds of the moving motions (m/s).
pub const SPEEDS_M_S: [f64; 3] = [1.0, 3.0, 5.0];
/// Mean winds (m/s), blowing across the target's initial course, toward the east.
pub const WINDS_M_S: [f64; 3] = [0.0, 3.0, 6.0];
/// Radius of the turning target's circle.
const TURN_RADIUS_M: f64 = 20.0;
/// The weaving target's sway: 2 m to each side every 8 s.
const WEAVE_AMPLITUDE_M: f64 = 2.0;
const WEAVE_PERIOD_S: f64 = 8.0;
/// How far ahead of the UAV the target starts, as in drop-20m.
const TARGET_AHEAD_M: f64 = 40.0;
/// Seeds of cell `c` are `base + c * SEEDS_PER_CELL + run`.
const SEEDS_PER_CELL: u64 = 10_000;

/// What the target does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Motion {
    Stopped,
    Straight { speed_m_s: f64 },
    Turning { speed_m_s: f64 },
    Weaving { speed_m_s: f64 },
}

impl Motion {
    /// The ten motions: stopped, then straight, turning and weaving at each speed.
    pub fn all() -> Vec<Self> {
        let kinds: [fn(f64) -> Self; 3] = [
            |speed_m_s| Self::Straight { speed_m_s },
            |speed_m_s| Self::Turning { speed_m_s },
            |speed_m_s| Self::Weaving { speed_m_s },
        ];
        std::iter::once(Self::Stopped)
            .chain(kinds.iter().flat_map(|kind| SPEEDS_M_S.map(kind)))
            .collect()
    }

    fn target(self) -> TargetMotion {
        let start_ned_m = Vector3::zeros();
        let north = |speed: f64| Vector3::new(speed, 0.0, 0.0);
        match self {
            Self::Stopped => TargetMotion::Stopped {
                at_ned_m: start_ned_m,
            },
            Self::Straight { speed_m_s } => TargetMotion::ConstantVelocity {
                start_ned_m,
                velocity_ned_m_s: north(speed_m_s),
            },
            Self::Turning { speed_m_s } => TargetMotion::Turning {
                start_ned_m,
                radius_m: TURN_RADIUS_M,
                speed_m_s,
            },
            Self::Weaving { speed_m_s } => TargetMotion::Weaving {
                start_ned_m,
                velocity_ned_m_s: north(speed_m_s),
                amplitude_m: WEAVE_AMPLITUDE_M,
                period_s: WEAVE_PERIOD_S,
            },
        }
    }
}

impl fmt::Display for Motion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Stopped => write!(f, "stopped"),
            Self::Straight { speed_m_s } => write!(f, "straight {speed_m_s}"),
            Self::Turning { speed_m_s } => write!(f, "turning {speed_m_s}"),
            Self::Weaving { speed_m_s } => write!(f, "weaving {speed_m_s}"),
        }
    }
}

/// One condition of the envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Cell {
    pub height_m: f64,
    pub motion: Motion,
    pub wind_m_s: f64,
}

impl Cell {
    /// The 120 cells, wind slowest, then height, then motion.
    pub fn all() -> Vec<Self> {
        let mut cells = Vec::new();
        for wind_m_s in WINDS_M_S {
            for height_m in HEIGHTS_M {
                for motion in Motion::all() {
                    cells.push(Self {
                        height_m,
                        motion,
                        wind_m_s,
                    });
                }
            }
        }
        cells
    }

    /// `base` (drop-20m's layout) flown at this cell's height, over its target, in its wind:
    /// the UAV starts `TARGET_AHEAD_M` behind the target with the camera on it.
    pub fn scenario(&self, base: &Scenario) -> Scenario {
        let mut s = base.clone();
        s.name = format!("{} at {self}", base.name);
        let world = &mut s.world;
        world.start_ned_m = Vector3::new(-TARGET_AHEAD_M, 0.0, world.ground_down_m - self.height_m);
        world.gimbal_start.tilt_rad = self.height_m.atan2(TARGET_AHEAD_M);
        world.target.motion = self.motion.target();
        world.wind.mean_ned_m_s = Vector3::new(0.0, self.wind_m_s, 0.0);
        s
    }

    /// `base` flying and releasing at the cell's height, in a window around it as wide as
    /// `base`'s around its own; the gate and every other setting are `base`'s.
    pub fn planner(&self, base: &PlannerConfig) -> PlannerConfig {
        let [low, high] = base.height_window_m;
        let nominal = base.release_height_m;
        PlannerConfig {
            release_height_m: self.height_m,
            height_window_m: [
                self.height_m - (nominal - low),
                self.height_m + (high - nominal),
            ],
            ..base.clone()
        }
    }
}

impl fmt::Display for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} m, {}, wind {} m/s",
            self.height_m, self.motion, self.wind_m_s
        )
    }
}

/// One cell's figures.
#[derive(Debug, Clone, Serialize)]
pub struct CellReport {
    #[serde(flatten)]
    pub cell: Cell,
    pub seeds_from: u64,
    #[serde(flatten)]
    pub summary: Summary,
}

impl CellReport {
    /// The cell's line of the table.
    fn row(&self, runs: u64) -> String {
        let metres = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.2}"));
        let achieved = self.summary.spread.map(|s| s.dispersion);
        let ratio = match (self.summary.cep50_ratio, self.summary.cep50_ratio_interval) {
            (Some(r), Some((lo, hi))) => format!("{r:.2} ({lo:.2}-{hi:.2})"),
            _ => "-".to_owned(),
        };
        let refusals: Vec<String> = self
            .summary
            .refusals
            .iter()
            .map(|(why, count)| format!("{count} {why:?}"))
            .collect();
        format!(
            "{:>5}m {:<12} {:>4}m/s {:>5}/{:<3} | {:>6} {:>6} | {:>6} {:>6} | {:>15}  {}",
            self.cell.height_m,
            self.cell.motion.to_string(),
            self.cell.wind_m_s,
            self.summary.released,
            runs,
            metres(achieved.map(|d| d.cep50_m)),
            metres(achieved.map(|d| d.r95_m)),
            metres(self.summary.predicted.map(|p| p.cep50_m)),
            metres(self.summary.predicted.map(|p| p.r95_m)),
            ratio,
            refusals.join(", ")
        )
    }

    /// Whether what this cell released met the campaign's goals.
    pub fn within_goals(&self) -> bool {
        self.summary.spread.as_ref().is_some_and(|s| {
            s.dispersion.cep50_m <= CEP50_GOAL_M && s.dispersion.r95_m <= R95_GOAL_M
        })
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct EnvelopeReport {
    pub scenario: String,
    pub runs_per_cell: u64,
    pub inputs: InputErrors,
    pub frames: Frames,
    /// The fusion's filter, by name.
    pub filter: &'static str,
    pub threads: usize,
    pub fit_variance_inflation: f64,
    pub cells: Vec<CellReport>,
    pub wall_s: f64,
    /// The heat maps, one per wind.
    pub plots: Vec<PathBuf>,
}

/// `runs_per_cell` engagements in each of `cells`, laid out from `base`, over `threads`;
/// `progress` is called after each engagement. Each run depends on its cell and seed alone.
pub fn evaluate(
    base: &Scenario,
    cells: &[Cell],
    runs_per_cell: u64,
    options: &Options,
    out: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<EnvelopeReport, LabError> {
    if runs_per_cell == 0 || cells.is_empty() {
        return Err(LabError::NoRuns);
    }
    let started = Instant::now();
    let ground = SimCamera::ground_of(base)?;
    let campaigns: Vec<Campaign> = cells
        .iter()
        .map(|cell| {
            let scenario = cell.scenario(base);
            Campaign::new(
                scenario,
                cell.planner(&options.planner),
                ground.clone(),
                options,
            )
        })
        .collect();
    options.prepare()?;
    let n = runs_per_cell as usize;
    let firsts: Vec<u64> = cells.iter().map(|cell| seeds_from(base, cell)).collect();
    let seed_of = |cell: usize, run: usize| firsts[cell] + run as u64;
    let endings = map_runs(
        cells.len() * n,
        options.threads,
        |i| engagement(&campaigns[i / n], seed_of(i / n, i % n)),
        progress,
    );
    let mut reports = Vec::with_capacity(cells.len());
    let mut endings = endings.into_iter();
    for (c, cell) in cells.iter().enumerate() {
        let mut outcomes = Outcomes::default();
        for (run, ending) in endings.by_ref().take(n).enumerate() {
            outcomes.add(ending.map_err(|source| LabError::Run {
                run: seed_of(c, run),
                source: Box::new(source),
            })?);
        }
        reports.push(CellReport {
            cell: *cell,
            seeds_from: firsts[c],
            summary: outcomes.summary(),
        });
    }
    let plots = heat_maps(&base.name, &reports, runs_per_cell, out)?;
    Ok(EnvelopeReport {
        scenario: base.name.clone(),
        runs_per_cell,
        inputs: options.inputs,
        frames: options.frames,
        threads: options.threads.count(),
        filter: options.fusion.filter.name(),
        fit_variance_inflation: options.planner.fit_variance_inflation,
        cells: reports,
        wall_s: started.elapsed().as_secs_f64(),
        plots,
    })
}

/// A cell's first seed, by its place in the whole grid: the same whichever cells run.
fn seeds_from(base: &Scenario, cell: &Cell) -> u64 {
    let place = Cell::all().iter().position(|c| c == cell).unwrap_or(0);
    base.seed + place as u64 * SEEDS_PER_CELL
}

/// One heat map per wind: heights down, motions across, each cell coloured by its CEP50
/// against the goals and labelled with it and its release rate.
fn heat_maps(
    name: &str,
    reports: &[CellReport],
    runs_per_cell: u64,
    out: &Path,
) -> Result<Vec<PathBuf>, LabError> {
    create_folder(out)?;
    let mut winds: Vec<f64> = reports.iter().map(|r| r.cell.wind_m_s).collect();
    winds.dedup();
    let mut paths = Vec::new();
    for wind in winds {
        let here: Vec<&CellReport> = reports.iter().filter(|r| r.cell.wind_m_s == wind).collect();
        let mut rows: Vec<f64> = here.iter().map(|r| r.cell.height_m).collect();
        rows.sort_by(f64::total_cmp);
        rows.dedup();
        let mut columns: Vec<String> = Vec::new();
        for r in &here {
            let label = r.cell.motion.to_string();
            if !columns.contains(&label) {
                columns.push(label);
            }
        }
        let cells: Vec<HeatCell> = here
            .iter()
            .map(|r| HeatCell {
                row: rows.iter().position(|h| *h == r.cell.height_m).unwrap_or(0),
                column: columns
                    .iter()
                    .position(|m| *m == r.cell.motion.to_string())
                    .unwrap_or(0),
                value: r.summary.spread.map(|s| s.dispersion.cep50_m),
                label: format!("{}/{runs_per_cell}", r.summary.released),
            })
            .collect();
        let path = out.join(format!("envelope-{name}-wind-{wind}.svg"));
        heat_map(
            &path,
            &format!("{name}: CEP50 (m) and releases per cell, mean wind {wind} m/s"),
            &rows.iter().map(|h| format!("{h} m")).collect::<Vec<_>>(),
            &columns,
            &cells,
            (CEP50_GOAL_M, 2.0 * CEP50_GOAL_M),
        )?;
        paths.push(path);
    }
    Ok(paths)
}

impl fmt::Display for EnvelopeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} cells of {}, {} runs each, inputs {}, fusion {}, the planner's fit variance inflation {}",
            self.cells.len(),
            self.scenario,
            self.runs_per_cell,
            self.inputs.name,
            self.filter,
            self.fit_variance_inflation
        )?;
        writeln!(
            f,
            "{:>6} {:<12} {:>6} {:>9} | {:>6} {:>6} | {:>6} {:>6} | {:>15}  refusals (runs without a release)",
            "height", "motion", "wind", "released", "CEP50", "R95", "CEP50", "R95", "achieved/pred."
        )?;
        writeln!(
            f,
            "{:>33} | {:^13} | {:^13} | {:^15}",
            "", "achieved", "predicted", "CEP50 (90% CI)"
        )?;
        for r in &self.cells {
            writeln!(f, "{}", r.row(self.runs_per_cell))?;
        }
        let releasing = self.cells.iter().filter(|r| r.summary.released > 0).count();
        let within = self.cells.iter().filter(|r| r.within_goals()).count();
        writeln!(
            f,
            "{within} of {releasing} releasing cells within CEP50 {CEP50_GOAL_M} m and R95 {R95_GOAL_M} m; {} cells never released",
            self.cells.len() - releasing
        )?;
        let runs = self.cells.len() as f64 * self.runs_per_cell as f64;
        writeln!(
            f,
            "wall {:.1} s on {} threads ({:.2} s per engagement)",
            self.wall_s,
            self.threads,
            self.wall_s / runs
        )?;
        for plot in &self.plots {
            writeln!(f, "heat map {}", plot.display())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use trackdrop_config::ServiceConfig;

    use super::*;
    use crate::campaign::Fusion;
    use crate::parallel::Threads;
    use crate::sensing::tests::drop_20m;

    #[test]
    fn the_grid_has_the_issues_120_cells_each_once() {
        let cells = Cell::all();
        assert_eq!(cells.len(), 4 * 10 * 3);
        for (i, a) in cells.iter().enumerate() {
            assert!(cells[i + 1..].iter().all(|b| b != a), "{a} twice");
        }
    }

    #[test]
    fn a_cells_scenario_puts_the_uav_at_its_height_behind_the_target_with_it_in_view() {
        let base = drop_20m();
        let cell = Cell {
            height_m: 40.0,
            motion: Motion::Turning { speed_m_s: 3.0 },
            wind_m_s: 6.0,
        };
        let s = cell.scenario(&base);
        s.validate().unwrap();
        assert_eq!(s.world.start_ned_m, Vector3::new(-40.0, 0.0, -40.0));
        assert_eq!(s.world.wind.mean_ned_m_s, Vector3::new(0.0, 6.0, 0.0));
        // The camera's axis through the target: 45 degrees down at 40 m over 40 m.
        assert!((s.world.gimbal_start.tilt_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!(matches!(
            s.world.target.motion,
            TargetMotion::Turning { speed_m_s, .. } if speed_m_s == 3.0
        ));
        let planner = cell.planner(&PlannerConfig::default());
        assert_eq!(planner.release_height_m, 40.0);
        assert!(planner.height_window_m[0] < 40.0 && 40.0 < planner.height_window_m[1]);
        planner.validate().unwrap();
    }

    #[test]
    fn a_cells_seeds_follow_its_place_in_the_grid_whichever_cells_run() {
        let base = drop_20m();
        let cells = Cell::all();
        for place in [0, 37, 119] {
            assert_eq!(
                seeds_from(&base, &cells[place]),
                base.seed + place as u64 * SEEDS_PER_CELL
            );
        }
    }

    #[test]
    fn an_envelope_of_no_cells_is_refused() {
        let out = tempfile::tempdir().unwrap();
        let options = Options {
            planner: PlannerConfig::default(),
            fusion: Fusion::default(),
            inputs: InputErrors::REALISTIC,
            frames: Frames::AroundPatches,
            threads: Threads::ONE,
        };
        let error = evaluate(&drop_20m(), &[], 1, &options, out.path(), &|| {}).unwrap_err();
        assert!(matches!(error, LabError::NoRuns), "{error}");
    }
}
