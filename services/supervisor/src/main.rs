use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Starts and watches every service of a deploy file (the same as `trackdrop run`).
#[derive(Parser)]
#[command(version)]
struct Args {
    /// The deploy file (TOML), e.g. deploy/sil.toml.
    deploy: PathBuf,
    /// Validate the deploy file and exit.
    #[arg(long)]
    check: bool,
    #[arg(long, env = "TRACKDROP_LOG", default_value = "info,zenoh=warn")]
    log_level: String,
    #[arg(long, env = "TRACKDROP_LOG_JSON")]
    log_json: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    trackdrop_supervision::supervise_main(&args.deploy, args.check, &args.log_level, args.log_json)
}
