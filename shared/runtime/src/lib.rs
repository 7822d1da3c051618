//! What every trackdrop service shares: its command line, config loading, logging, the clock,
//! stop signals, health counters and heartbeats, and the stamping of outgoing messages.
//!
//! A service's `main` is [`service_main`] around a `run` function of its library part; tests
//! call that `run` directly with an in-process bus and a [`ManualClock`].

mod args;
mod clock;
mod counters;
mod exit;
mod logging;
mod node;
mod one_line;
mod outbox;
mod stop;

pub use args::ServiceArgs;
pub use clock::{unix_ms, unix_ns, Clock, ManualClock, MonotonicClock};
pub use counters::SharedCounters;
#[cfg(feature = "iceoryx2")]
pub use exit::ipc_service_main;
pub use exit::{service_main, RunError, EXIT_CONFIG, EXIT_FAILURE, EXIT_UNAVAILABLE};
pub use logging::init_logging;
pub use node::{ServiceNode, DEFAULT_HEARTBEAT_PERIOD};
pub use one_line::one_line;
pub use outbox::Outbox;
pub use stop::StopFlag;
pub use trackdrop_config::{
    load_config, parse_config, read_text, require, require_non_negative, require_ordered,
    require_positive, require_rate, ConfigError, Invalid, ServiceConfig,
};
