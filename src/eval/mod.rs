//! `trackdrop eval ...`: the evaluations of the lab (`trackdrop-lab`) whose figures
//! docs/results.md reports, printed as tables or JSON.

use std::num::NonZeroUsize;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use trackdrop_lab::envelope::{self, Cell};
use trackdrop_lab::inputs::InputErrors;
use trackdrop_lab::parallel::Threads;
use trackdrop_lab::sensing::Frames;
use trackdrop_lab::{ballistics, campaign, drops, fusion, gimbal};
use trackdrop_sim::scenario::Scenario;

#[derive(clap::Subcommand)]
pub enum EvalCommand {
    /// Time of fall, drift, closed form vs RK4, and the miss caused by each error source.
    Ballistics {
        /// Print the tables as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The paper's 5.1 fusion protocol: error model fit and Tab. 3 on simulated observations,
    /// with the height from a barometer (the paper's) and a rangefinder (our variant), and
    /// with --rendered on the rendering simulator's scenarios; writes Fig. 3, 4 and 5 as SVG.
    Fusion {
        /// Folder for the plots.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
        /// Also run the protocol on the rendering simulator: static-80m, test1, test2 and
        /// test3 from this folder.
        #[arg(long, num_args = 0..=1, default_missing_value = "deploy/scenarios")]
        rendered: Option<PathBuf>,
        /// With --rendered: write the error model fitted on the rendered static run (the
        /// simulator's default sensors) here, as `fit-error-model` writes one: the model of
        /// the SIL's DAC-CV alternative (deploy/sil/error-model.json, which
        /// deploy/sil/fusion-dac-cv.toml names).
        #[arg(long, requires = "rendered")]
        model_out: Option<PathBuf>,
        /// Print the tables as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The paper's 5.2 gimbal scenarios for the damped Jacobian, the undamped pseudo-inverse
    /// and PD angle tracking; writes SVG plots.
    Gimbal {
        /// Folder for the plots.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
        /// Print the table as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Monte Carlo of whole engagements in-process (world, rendered camera, detector,
    /// geolocator, tracker, gimbal, planner): CEP50, R95, refusals, and a scatter plot.
    Drops {
        #[arg(long, default_value = "deploy/scenarios/drop-20m.toml")]
        scenario: PathBuf,
        #[arg(long, default_value_t = 200)]
        runs: u64,
        /// What the planner and the hardware get: `realistic` (a wind estimate 0.5 m/s off,
        /// drag 10% off, the gripper 10 ms off, 1% of frames lost, the camera's jitter) or
        /// `oracle` (the true wind and drag, an exact gripper, every frame).
        #[arg(long, value_enum, default_value_t = Inputs::Realistic)]
        inputs: Inputs,
        /// Instead, the same seeds with the oracle's inputs, each realistic error source alone
        /// and all of them: what each costs through the whole pipeline.
        #[arg(long, conflicts_with = "inputs")]
        breakdown: bool,
        #[command(flatten)]
        run: RunArgs,
        /// Folder for the plot.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Whole engagements over the operating envelope: release heights 15, 20, 30 and 40 m,
    /// ten target motions (stopped; straight, turning and weaving at 1, 3 and 5 m/s) and mean
    /// winds of 0, 3 and 6 m/s, 120 cells with fixed seeds each; per cell the release rate,
    /// CEP50, R95, the planner's predicted CEP50 and the refusals, and a heat map per wind.
    Envelope {
        /// The layout every cell starts from (the UAV 40 m behind the target).
        #[arg(long, default_value = "deploy/scenarios/drop-20m.toml")]
        scenario: PathBuf,
        /// Engagements per cell.
        #[arg(long, default_value_t = 10)]
        runs: u64,
        /// Only the cells whose name holds this text, as the table writes them
        /// (`--only "30 m, stopped"`, `--only "wind 6"`); each keeps its own seeds.
        #[arg(long)]
        only: Option<String>,
        #[arg(long, value_enum, default_value_t = Inputs::Realistic)]
        inputs: Inputs,
        #[command(flatten)]
        run: RunArgs,
        /// Folder for the heat maps.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

/// How the engagements of a campaign run.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The planner's config: a TOML of the planner service's keys for the planner itself (not
    /// `rate_hz` nor `operators`); without it, the defaults the deploys fly.
    #[arg(long)]
    planner: Option<PathBuf>,
    /// The fusion's config: a fusion service TOML (its filter, error model and tracker), as
    /// the SIL deploy flies it by default.
    #[arg(long, default_value = "deploy/sil/fusion.toml")]
    fusion: PathBuf,
    /// The first seed (default: the scenario's); other seeds than the published figures',
    /// for a calibration.
    #[arg(long)]
    seed: Option<u64>,
    /// Threads to spread the runs over (default: one per core).
    #[arg(long)]
    threads: Option<NonZeroUsize>,
    /// What the camera renders for the detector: `around-patches` (only around the target and
    /// the distractors; the detector finds the same) or `whole` (every pixel, as the
    /// simulator service renders).
    #[arg(long, value_enum, default_value_t = FramesArg::AroundPatches)]
    frames: FramesArg,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum FramesArg {
    AroundPatches,
    Whole,
}

impl RunArgs {
    fn options(&self, inputs: Inputs) -> anyhow::Result<campaign::Options> {
        Ok(campaign::Options {
            planner: campaign::planner_config(self.planner.as_deref())?,
            fusion: campaign::Fusion::load(&self.fusion)?,
            inputs: inputs.errors(),
            frames: match self.frames {
                FramesArg::AroundPatches => Frames::AroundPatches,
                FramesArg::Whole => Frames::Whole,
            },
            threads: self.threads.map_or_else(Threads::all_cores, Threads::new),
        })
    }

    /// The scenario at `path`, its seed the one asked for.
    fn scenario(&self, path: &std::path::Path) -> anyhow::Result<Scenario> {
        let mut scenario = Scenario::load(path)?;
        scenario.seed = self.seed.unwrap_or(scenario.seed);
        Ok(scenario)
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Inputs {
    Realistic,
    Oracle,
}

impl Inputs {
    fn errors(self) -> InputErrors {
        match self {
            Self::Realistic => InputErrors::REALISTIC,
            Self::Oracle => InputErrors::ORACLE,
        }
    }
}

pub fn run(command: EvalCommand) -> anyhow::Result<()> {
    match command {
        EvalCommand::Ballistics { json } => print(&ballistics::evaluate()?, json),
        EvalCommand::Gimbal { out, json } => print(&gimbal::evaluate(&out)?, json),
        EvalCommand::Fusion {
            out,
            rendered,
            model_out,
            json,
        } => {
            // Loaded before any work starts, so that a missing or broken file is said at once.
            let rendered = rendered
                .as_deref()
                .map(fusion::RenderedScenarios::load)
                .transpose()?;
            let report = fusion::evaluate(&out, rendered)?;
            if let Some(path) = model_out {
                let model = report
                    .evaluations
                    .iter()
                    .find(|e| e.source == fusion::Source::Rendered)
                    .map(|e| e.error_model)
                    .context("the rendered evaluation gave no error model")?;
                std::fs::write(&path, serde_json::to_string_pretty(&model)? + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
                eprintln!("error model written to {}", path.display());
            }
            print(&report, json)
        }
        EvalCommand::Drops {
            scenario,
            runs,
            inputs,
            breakdown,
            run,
            out,
            json,
        } => {
            let scenario = run.scenario(&scenario)?;
            let options = run.options(inputs)?;
            if breakdown {
                let rows = InputErrors::breakdown().len() as u64;
                let bar = indicatif::ProgressBar::new(rows * runs);
                let report = drops::breakdown(&scenario, runs, &options, &out, &|| bar.inc(1));
                bar.finish_and_clear();
                return print(&report?, json);
            }
            let bar = indicatif::ProgressBar::new(runs);
            let report = drops::evaluate(&scenario, runs, &options, &out, &|| bar.inc(1));
            bar.finish_and_clear();
            print(&report?, json)
        }
        EvalCommand::Envelope {
            scenario,
            runs,
            only,
            inputs,
            run,
            out,
            json,
        } => {
            let scenario = run.scenario(&scenario)?;
            let options = run.options(inputs)?;
            let cells: Vec<Cell> = Cell::all()
                .into_iter()
                .filter(|c| {
                    only.as_ref()
                        .is_none_or(|o| c.to_string().contains(o.as_str()))
                })
                .collect();
            anyhow::ensure!(!cells.is_empty(), "no cell's name holds {only:?}");
            let bar = indicatif::ProgressBar::new(cells.len() as u64 * runs);
            let report =
                envelope::evaluate(&scenario, &cells, runs, &options, &out, &|| bar.inc(1));
            bar.finish_and_clear();
            print(&report?, json)
        }
    }
}

fn print(report: &(impl Serialize + std::fmt::Display), json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}
