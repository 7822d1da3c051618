//! Liveness and health: heartbeats from every service, the supervisor's table, service events.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, BoundedVec, FixedStr, Header, Name};

/// How a service says it is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum ServiceState {
    #[default]
    Starting,
    Running,
    /// Running, but an input is missing or stale; its output must not be trusted for a release.
    Degraded,
    Stopping,
}

/// Message counters every service keeps and reports in its heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Counters {
    pub received: u64,
    pub published: u64,
    /// Malformed, invalid or undecodable input, dropped.
    pub rejected: u64,
    /// Too old or out of order, dropped.
    pub stale: u64,
}

/// Why a service is not `Running` as it should, or why it rejected input: one short line.
pub type Reason = FixedStr<96>;

/// How many rejected inputs had one reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct RejectionCount {
    /// The reason with its numbers left out, so that one kind of fault is one line.
    pub reason: Reason,
    pub count: u64,
}

/// The reasons a heartbeat carries: the most frequent, so that one flood cannot hide the rest
/// (the counters' `rejected` holds the total).
pub const MAX_REJECTION_REASONS: usize = 6;

/// Published by every service at a fixed rate; `header.source` names it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Heartbeat {
    pub header: Header,
    pub state: ServiceState,
    pub pid: u32,
    pub counters: Counters,
    /// Why the state is `Degraded`; empty otherwise.
    pub reason: Reason,
    /// Rejected inputs by reason, most frequent first.
    pub rejections: BoundedVec<RejectionCount, MAX_REJECTION_REASONS>,
}

/// The supervisor's view of one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum SupervisedState {
    #[default]
    NotStarted,
    Running,
    /// Exited or missed its heartbeats; waits out its backoff before the next start.
    BackingOff,
    /// Exited and its policy does not restart it, or it restarted too often.
    Stopped,
    GaveUp,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct ServiceHealth {
    pub name: Name,
    pub state: SupervisedState,
    /// The service's own state from its last heartbeat.
    pub reported: ServiceState,
    pub pid: u32,
    pub restarts: u32,
    /// Age of the last heartbeat; `u64::MAX` when none arrived since the last start.
    pub heartbeat_age_ns: u64,
    pub last_exit_code: i32,
    pub counters: Counters,
    /// The service's own reason for its reported state, from its last heartbeat.
    pub reason: Reason,
}

pub const MAX_SUPERVISED_SERVICES: usize = 16;

/// The supervisor's table of every service it runs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Health {
    pub header: Header,
    pub services: BoundedVec<ServiceHealth, MAX_SUPERVISED_SERVICES>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum EventKind {
    #[default]
    Started,
    Exited,
    Restarted,
    HeartbeatMissed,
    Degraded,
    /// Too many restarts within the window: the supervisor stopped trying.
    GaveUp,
    Stopped,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct ServiceEvent {
    pub header: Header,
    pub service: Name,
    pub kind: EventKind,
    pub pid: u32,
    pub exit_code: i32,
    pub detail: FixedStr<64>,
}

impl_message!(Heartbeat, Health, ServiceEvent);
