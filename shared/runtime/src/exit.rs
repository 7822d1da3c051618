//! How a service process starts and what its exit code means.
//!
//! | code | meaning | supervisor's reading |
//! |------|---------|----------------------|
//! | 0    | stopped on request (SIGINT/SIGTERM) or finished | done |
//! | 1    | failed while running | restart per policy |
//! | 2    | bad command line | a deploy-file error: restarting will not help |
//! | 69   | the bus or a device is unavailable | restart per policy |
//! | 78   | the config file is missing or invalid | a deploy-file error |

use std::process::ExitCode;

use clap::Parser;

#[cfg(feature = "iceoryx2")]
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{OpenError, ReceiveError, SendError, WaitError};

use crate::{init_logging, load_config, ConfigError, ServiceArgs, ServiceConfig, StopFlag};

pub const EXIT_FAILURE: u8 = 1;
pub const EXIT_UNAVAILABLE: u8 = 69;
pub const EXIT_CONFIG: u8 = 78;

/// Why a service stopped other than on request.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Send(#[from] SendError),
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// A device, port or peer the service needs is not there (a busy port, a missing camera).
    #[error("{0}")]
    Unavailable(String),
    #[error("{0}")]
    Failed(String),
}

impl RunError {
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::Config(_) => EXIT_CONFIG,
            RunError::Open(_) | RunError::Unavailable(_) => EXIT_UNAVAILABLE,
            _ => EXIT_FAILURE,
        }
    }
}

/// The whole `main` of a service: parses the command line, sets up logging, loads and checks
/// the config (`--check` prints it and exits), raises the stop flag on SIGINT/SIGTERM, runs
/// `run`, and turns the outcome into an exit code. `kind` names the service when the command
/// line does not.
pub fn service_main<C, F>(kind: &str, run: F) -> ExitCode
where
    C: ServiceConfig,
    F: FnOnce(ServiceArgs, C, StopFlag) -> Result<(), RunError>,
{
    let mut args = ServiceArgs::parse();
    init_logging(&args.log_level, args.log_json);
    let name = args.name.get_or_insert_with(|| kind.to_owned()).clone();
    let config: C = match load_config(args.config.as_deref()) {
        Ok(config) => config,
        Err(e) => return fail(&name, &RunError::Config(e)),
    };
    if args.check {
        return match toml::to_string_pretty(&config) {
            Ok(text) => {
                println!("{text}");
                ExitCode::SUCCESS
            }
            Err(e) => fail(
                &name,
                &RunError::Failed(format!("cannot print the config: {e}")),
            ),
        };
    }
    let stop = match StopFlag::on_signals() {
        Ok(stop) => stop,
        Err(e) => {
            return fail(
                &name,
                &RunError::Failed(format!("cannot install signal handlers: {e}")),
            )
        }
    };
    tracing::info!(service = %name, vehicle = %args.vehicle, pid = std::process::id(), "starting");
    match run(args, config, stop) {
        Ok(()) => {
            tracing::info!(service = %name, "stopped");
            ExitCode::SUCCESS
        }
        Err(e) => fail(&name, &e),
    }
}

#[cfg(feature = "iceoryx2")]
/// [`service_main`] for a service on the shared-memory bus: opens this process's iceoryx2 node
/// (cleaning up after dead predecessors) and hands `run` a ready [`ServiceNode`].
pub fn ipc_service_main<C, F>(kind: &str, run: F) -> ExitCode
where
    C: ServiceConfig,
    F: FnOnce(&mut crate::ServiceNode<IpcBus>, C) -> Result<(), RunError>,
{
    service_main(kind, |args, config, stop| {
        let name = args.name.as_deref().unwrap_or(kind);
        let bus = IpcBus::open(&args.vehicle, name)?;
        let mut node = crate::ServiceNode::new(
            bus,
            std::sync::Arc::new(crate::MonotonicClock),
            &args.vehicle,
            name,
            stop,
        )?;
        run(&mut node, config)
    })
}

fn fail(name: &str, error: &RunError) -> ExitCode {
    tracing::error!(service = %name, error = %error, "exiting");
    ExitCode::from(error.exit_code())
}
