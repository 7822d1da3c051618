//! MAVLink as the autopilots speak it, in one crate for the bridge and for the simulator's
//! MAVLink face: units and angle conventions (`units`), which autopilot is on the other end
//! and its modes and mount conventions (`profile`), the boot-time clock (`boot_clock`), and
//! the bridge's pure steps: messages in to bus state (`inbound`, `state`, `gimbal`) and the
//! pipeline's commands out as messages (`outbound`, `gimbal::mount_rates`, `engagement`),
//! the commands that wait for their ACK (`commands`), and what is due by the clock
//! (`schedule`). Nothing here does I/O (sending is a
//! closure the caller passes); time comes in as an argument.

pub mod boot_clock;
mod bridge_config;
pub mod commands;
pub mod engagement;
pub mod gimbal;
pub mod inbound;
pub mod link_budget;
pub mod outbound;
pub mod payload;
pub mod profile;
pub mod schedule;
pub mod state;
pub mod streams;
pub mod tlog;
pub mod units;
pub mod vehicle;

pub use bridge_config::{BridgeConfig, LinkConfig};

/// Who the bridge talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    pub system: u8,
    pub component: u8,
    /// 0: every gimbal.
    pub gimbal_device_id: u8,
}

/// Why a message could not become state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Rejected {
    /// A value the message's definition does not allow to be NaN or infinite, or an infinity
    /// where NaN is the only way to say "unknown".
    #[error("{0} with a non-finite value")]
    NotFinite(&'static str),
    #[error("{0} with a quaternion that is not a rotation")]
    NotARotation(&'static str),
    #[error("no position yet to go with the attitude")]
    NoPosition,
    #[error("no attitude yet to refer an earth-frame gimbal to")]
    NoAttitude,
    /// The heartbeat came from an autopilot whose mount conventions are not known, and none
    /// are configured.
    #[error("a gimbal status from an autopilot whose conventions are not known (set `autopilot` or the gimbal keys in the bridge's config)")]
    UnknownConventions,
    /// The first gimbal status of a mount that reports no rates: its rate needs a second.
    #[error("a gimbal status without rates needs the one before it")]
    NoRateYet,
}

impl Rejected {
    /// Good input that waits for another message, not bad input.
    pub fn is_waiting(self) -> bool {
        matches!(
            self,
            Rejected::NoPosition | Rejected::NoAttitude | Rejected::NoRateYet
        )
    }
}
