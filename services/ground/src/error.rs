use std::net::SocketAddr;

use trackdrop_bus::{OpenError, ReceiveError};
use trackdrop_runtime::ConfigError;

use crate::operator::KeyError;

/// Why the ground station, or an operator command's link, could not do its work.
#[derive(Debug, thiserror::Error)]
pub enum GroundError {
    #[error("cannot reach vehicle `{vehicle}` at {endpoints}: is `trackdrop run` up there?")]
    Unreachable {
        vehicle: String,
        endpoints: String,
        #[source]
        source: OpenError,
    },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Key(#[from] KeyError),
    #[error("cannot follow the vehicle's topics: {0}")]
    Subscribe(#[from] OpenError),
    #[error("the link broke: {0}")]
    Receive(#[from] ReceiveError),
    #[error("cannot start the dashboard's runtime: {0}")]
    Runtime(#[source] std::io::Error),
    #[error("cannot listen on {listen}: {source}")]
    Listen {
        listen: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("Foxglove live: {0}")]
    Foxglove(String),
    #[error("the dashboard server failed: {0}")]
    Serve(#[source] std::io::Error),
}
