//! `trackdrop eval ...`: the evaluations whose figures docs/results.md reports.

mod ballistics;
mod drops;
mod fusion;
mod gimbal;
mod plot;
mod rendered;
mod sensing;

use std::path::PathBuf;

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
        /// Folder for the plot.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: EvalCommand) -> anyhow::Result<()> {
    if let EvalCommand::Drops {
        scenario,
        runs,
        out,
        json,
    } = &command
    {
        return drops::run(scenario, *runs, out, *json);
    }
    match command {
        EvalCommand::Ballistics { json } => ballistics::run(json),
        EvalCommand::Gimbal { out, json } => gimbal::run(&out, json),
        EvalCommand::Fusion {
            out,
            rendered,
            json,
        } => fusion::run(&out, rendered.as_deref(), json),
        EvalCommand::Drops { .. } => unreachable!("handled above"),
    }
}
