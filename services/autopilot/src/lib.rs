//! The autopilot bridge: MAVLink 2 to ArduPilot (or the simulator) on one side, the bus on the
//! other. It asks for the state streams, turns them into `UavState` and `GimbalState` on the
//! companion's clock, and sends the pipeline's gimbal rates, guidance and release as the
//! autopilot expects them, checking each command's COMMAND_ACK. The conventions and the
//! decisions are `trackdrop_mavlink`'s, the connection `trackdrop_mavlink_link`'s; this crate is
//! the loop. A lost link stops the state (consumers see it go stale) and marks the service
//! degraded.

mod service;

pub use service::run;
pub use trackdrop_mavlink::BridgeConfig;
