//! A service's log lines on the bus, so that the flight log and the ground show them beside
//! the data they explain (Foxglove's Log panel), not only on the vehicle's terminal.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, FixedStr, Header};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum LogLevel {
    Debug,
    #[default]
    Info,
    Warn,
    Error,
}

/// One line a service logged (at `info` and above); the header's source is the service.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct LogLine {
    pub header: Header,
    pub level: LogLevel,
    /// Where in the code: the module path (`trackdrop_planner`).
    pub target: FixedStr<48>,
    /// The message and its fields (`planner state=Approaching refusal=None`), cut at 200 bytes.
    pub message: FixedStr<200>,
}

impl_message!(LogLine);
