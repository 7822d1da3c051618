use std::process::ExitCode;

use clap::Parser;

/// The trackdrop ground station: a web dashboard of one or more vehicles over Zenoh.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    args: trackdrop_ground::GroundArgs,
    #[arg(long, default_value = "info")]
    log_level: String,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    trackdrop_runtime::init_logging(&cli.log_level, false);
    match trackdrop_ground::run(&cli.args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", trackdrop_runtime::one_line(&e));
            ExitCode::FAILURE
        }
    }
}
