//! `trackdrop`: the user's entry point.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench;
mod eval;
mod geolocate;
mod status;

#[derive(Parser)]
#[command(
    version,
    about = "trackdrop: vision-based gimbal tracking and payload release"
)]
struct Cli {
    #[arg(
        long,
        global = true,
        env = "TRACKDROP_LOG",
        default_value = "info,zenoh=warn"
    )]
    log_level: String,
    #[arg(long, global = true, env = "TRACKDROP_LOG_JSON")]
    log_json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start the supervisor with a deploy file: every service it lists runs and is watched.
    Run(trackdrop_supervision::SuperviseArgs),
    /// Print the supervisor's health table, received over Zenoh.
    Status(status::StatusArgs),
    /// Pixels to ground points: JSON lines on stdin (or a file) to JSON lines on stdout
    /// (docs/geolocate.md).
    Geolocate {
        /// Read from this file instead of stdin.
        input: Option<std::path::PathBuf>,
    },
    /// Evaluations of the pure cores against the paper's scenarios.
    Eval {
        #[command(subcommand)]
        eval: eval::EvalCommand,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        bench: bench::BenchCommand,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => {
            trackdrop_supervision::supervise_main(&args, &cli.log_level, cli.log_json)
        }
        Command::Status(args) => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(status::run(&args))
        }
        Command::Geolocate { input } => report(geolocate::run(input)),
        Command::Eval { eval } => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(eval::run(eval))
        }
        Command::Bench { bench } => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(bench::run(bench))
        }
    }
}

fn report(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
