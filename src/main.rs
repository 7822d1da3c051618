//! `trackdrop`: the user's entry point.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

// The CLI is assembled from features: `ground` (the operator's side, Zenoh only), `vehicle`
// (on board and beside the simulator) and `lab` (the evaluations); all three by default.
#[cfg(feature = "vehicle")]
mod actuate;
#[cfg(feature = "ground")]
mod authorize;
#[cfg(feature = "vehicle")]
mod bench;
#[cfg(feature = "ground")]
mod certs;
#[cfg(feature = "lab")]
mod eval;
#[cfg(feature = "vehicle")]
mod flight_report;
#[cfg(feature = "vehicle")]
mod fusion_cli;
#[cfg(feature = "vehicle")]
mod geolocate;
#[cfg(feature = "vehicle")]
mod replay;
mod schema_cli;
#[cfg(feature = "vehicle")]
mod sim;
#[cfg(feature = "ground")]
mod status;
#[cfg(feature = "ground")]
mod tail;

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
    #[cfg(feature = "vehicle")]
    /// Start the supervisor with a deploy file: every service it lists runs and is watched.
    Run(trackdrop_supervision::SuperviseArgs),
    #[cfg(feature = "ground")]
    /// Print the supervisor's health table, received over Zenoh.
    Status(status::StatusArgs),
    #[cfg(feature = "vehicle")]
    /// Pixels to ground points: JSON lines on stdin (or a file) to JSON lines on stdout
    /// (docs/geolocate.md).
    Geolocate {
        /// Read from this file instead of stdin.
        input: Option<std::path::PathBuf>,
    },
    #[cfg(feature = "vehicle")]
    /// Fit the observation error model (paper eqs 15-19) to observations with ground truth.
    FitErrorModel {
        /// JSON lines or CSV: `features` and `error_m`, or `point_ned_m` and `truth_ned_m`; or a
        /// SIL flight log (.mcap), whose observations are scored against its simulator truth.
        #[arg(long)]
        input: std::path::PathBuf,
        /// Where to write the model (JSON), for `fuse --model` and the fusion service.
        #[arg(long)]
        out: std::path::PathBuf,
        /// Use eq 16 as printed instead of eq 15 made linear.
        #[arg(long)]
        eq16: bool,
        /// A real flight's log over a stationary target surveyed at this latitude and
        /// longitude (degrees, `LAT,LON`): each observation is scored by its ground distance
        /// from it, as the paper fitted its model on static-target runs.
        #[arg(long, value_parser = fusion_cli::latitude_longitude, value_name = "LAT,LON")]
        surveyed_target: Option<[f64; 2]>,
    },
    #[cfg(feature = "vehicle")]
    /// Run a filter and the Algorithm 1 tracker over recorded observations (JSON lines, CSV or
    /// a flight log, .mcap).
    Fuse {
        #[arg(long, value_enum, default_value = "dac-kf")]
        filter: fusion_cli::FilterKind,
        #[arg(long)]
        input: std::path::PathBuf,
        /// Output JSON lines (default: stdout).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
        /// The error model for dac-kf.
        #[arg(long)]
        model: Option<std::path::PathBuf>,
        /// R of the KF (m^2 per axis); also the AUKF's initial R and, as its square root, the
        /// Improved-KF's sigma at 100 m.
        #[arg(long, default_value_t = 0.25)]
        measurement_m2: f64,
        /// Q of the KF and the Improved-KF, m^2 per axis and step.
        #[arg(long, default_value_t = 0.05)]
        process_m2: f64,
    },
    #[cfg(feature = "lab")]
    /// Evaluations of the pure cores against the paper's scenarios.
    Eval {
        #[command(subcommand)]
        eval: eval::EvalCommand,
    },
    #[cfg(feature = "ground")]
    /// Ground station: sign and send the operator's authorization (or abort) to the vehicle.
    Authorize(authorize::AuthorizeArgs),
    #[cfg(feature = "ground")]
    /// Ground station: withdraw every authorization on the vehicle now.
    Abort(authorize::AbortArgs),
    #[cfg(feature = "vehicle")]
    /// On the vehicle: move the gimbal, fly a setpoint or fire the gripper by hand (bench
    /// tests), over the local bus only.
    Actuate(actuate::ActuateArgs),
    #[cfg(feature = "ground")]
    /// Print a topic the vehicle routes to the ground, as JSON lines.
    Tail(tail::TailArgs),
    #[cfg(feature = "vehicle")]
    /// Summarise a recorded flight (MCAP): timeline, miss, latency, drops, rates, counters.
    Report(flight_report::ReportArgs),
    #[cfg(feature = "vehicle")]
    /// Play a recorded flight (MCAP) back onto the bus, or re-run fusion on it offline.
    Replay(replay::ReplayArgs),
    #[cfg(feature = "ground")]
    /// The ground station: a web dashboard of one or more vehicles, with Authorize and Abort.
    Ground(trackdrop_ground::GroundArgs),
    #[cfg(feature = "ground")]
    /// Make an operator key pair: the private key to FILE, the public key printed.
    Keygen {
        #[arg(long)]
        out: std::path::PathBuf,
    },
    #[cfg(feature = "ground")]
    /// Certificates for the Zenoh link's mutual TLS: the fleet's CA, and one per vehicle or
    /// ground station.
    Certs {
        #[command(subcommand)]
        certs: certs::CertsCommand,
    },
    #[cfg(feature = "vehicle")]
    /// Play a scenario: in real time as the simulator service, or --fast in-process.
    Sim(sim::SimArgs),
    /// The layout of every message as the vehicle serves it on Zenoh (JSON), or the
    /// catalogue's generated tables rewritten (`--docs docs/messages.md`).
    Schema(schema_cli::SchemaArgs),
    #[cfg(feature = "vehicle")]
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        bench: bench::BenchCommand,
    },
}

impl Command {
    /// The supervisor and the ground station serve until stopped.
    fn serves(&self) -> bool {
        match self {
            #[cfg(feature = "vehicle")]
            Command::Run(_) => true,
            #[cfg(feature = "ground")]
            Command::Ground(_) => true,
            _ => false,
        }
    }
}

/// Commands that print and end behave like other Unix tools when their reader goes away
/// (`trackdrop status --json | head`): they end quietly instead of panicking on the closed pipe.
/// The supervisor and the ground station keep Rust's default (ignore), so that a closed
/// terminal never takes the stack down with them.
fn end_quietly_on_a_closed_pipe() {
    // SAFETY: restores the default disposition of one signal before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if !cli.command.serves() {
        end_quietly_on_a_closed_pipe();
    }
    match cli.command {
        #[cfg(feature = "vehicle")]
        Command::Run(args) => {
            trackdrop_supervision::supervise_main(&args, &cli.log_level, cli.log_json)
        }
        #[cfg(feature = "ground")]
        Command::Status(args) => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(status::run(&args))
        }
        #[cfg(feature = "vehicle")]
        Command::Geolocate { input } => report(geolocate::run(input)),
        #[cfg(feature = "vehicle")]
        Command::FitErrorModel {
            input,
            out,
            eq16,
            surveyed_target,
        } => {
            let form = if eq16 {
                trackdrop_fusion::error_model::ModelForm::Eq16
            } else {
                trackdrop_fusion::error_model::ModelForm::Eq15
            };
            report(fusion_cli::fit(&input, &out, form, surveyed_target))
        }
        #[cfg(feature = "vehicle")]
        Command::Fuse {
            filter,
            input,
            out,
            model,
            measurement_m2,
            process_m2,
        } => report(fusion_cli::fuse(
            &input,
            out,
            filter,
            model,
            measurement_m2,
            process_m2,
        )),
        #[cfg(feature = "lab")]
        Command::Eval { eval } => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(eval::run(eval))
        }
        #[cfg(feature = "ground")]
        Command::Authorize(args) => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(authorize::run(&args))
        }
        #[cfg(feature = "ground")]
        Command::Abort(args) => report(authorize::abort(&args)),
        #[cfg(feature = "vehicle")]
        Command::Actuate(args) => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(actuate::run(&args))
        }
        #[cfg(feature = "ground")]
        Command::Tail(args) => report(tail::run(&args)),
        Command::Schema(args) => report(schema_cli::run(&args)),
        #[cfg(feature = "ground")]
        Command::Keygen { out } => report(authorize::keygen(&out)),
        #[cfg(feature = "ground")]
        Command::Certs { certs } => report(certs::run(&certs)),
        #[cfg(feature = "vehicle")]
        Command::Report(args) => report(flight_report::run(&args)),
        #[cfg(feature = "ground")]
        Command::Ground(args) => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(trackdrop_ground::run(&args).map_err(anyhow::Error::from))
        }
        #[cfg(feature = "vehicle")]
        Command::Replay(args) => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(replay::run(&args))
        }
        #[cfg(feature = "vehicle")]
        Command::Sim(args) => {
            trackdrop_runtime::init_logging(&cli.log_level, cli.log_json);
            report(sim::run(&args))
        }
        #[cfg(feature = "vehicle")]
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
            eprintln!("error: {}", trackdrop_runtime::one_line(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
