use std::process::ExitCode;

use clap::Parser;
use trackdrop_supervision::SuperviseArgs;

/// Starts and watches every service of a deploy file (the same as `trackdrop run`).
#[derive(Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    supervise: SuperviseArgs,
    #[arg(long, env = "TRACKDROP_LOG", default_value = "info,zenoh=warn")]
    log_level: String,
    #[arg(long, env = "TRACKDROP_LOG_JSON")]
    log_json: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    trackdrop_supervision::supervise_main(&args.supervise, &args.log_level, args.log_json)
}
