use std::path::PathBuf;

/// The command line every service binary accepts.
#[derive(Debug, Clone, clap::Parser)]
pub struct ServiceArgs {
    /// TOML config file; without it the service runs on its defaults.
    #[arg(long, env = "TRACKDROP_CONFIG")]
    pub config: Option<PathBuf>,
    /// Vehicle id: every topic lives under `trackdrop/<vehicle>/`.
    #[arg(long, env = "TRACKDROP_VEHICLE", default_value = "uav1")]
    pub vehicle: String,
    /// Instance name, as the deploy file calls this service; defaults to the service's kind.
    #[arg(long, env = "TRACKDROP_SERVICE_NAME")]
    pub name: Option<String>,
    /// Log filter, e.g. `info` or `trackdrop=debug,zenoh=warn`.
    #[arg(long, env = "TRACKDROP_LOG", default_value = "info,zenoh=warn")]
    pub log_level: String,
    /// Log as JSON lines instead of text.
    #[arg(long, env = "TRACKDROP_LOG_JSON")]
    pub log_json: bool,
    /// Validate the config file, print it with every default filled in, and exit.
    #[arg(long)]
    pub check: bool,
}
