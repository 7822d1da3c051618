//! The autopilot bridge: MAVLink 2 to ArduPilot (or PX4, or the simulator) on one side, the
//! bus on the other. It asks for the state streams, turns them into `UavState` and
//! `GimbalState` on the companion's clock, and sends the pipeline's gimbal rates, guidance and
//! release as the messages ArduPilot expects, checking the release's COMMAND_ACK. A lost link
//! stops the state (consumers see it go stale) and marks the service degraded.

pub mod boot_clock;
pub mod convert;
pub mod inbound;
pub mod link;
mod service;

pub use service::{run, BridgeConfig};
