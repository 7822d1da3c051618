//! The fuzz targets' bodies: each takes arbitrary bytes down one path that input from outside
//! the process takes (the autopilot's link, a bus or Zenoh payload, an operator command, a
//! config or deploy file, a user's log for `fuse`, `fit-error-model` and `geolocate`, a flight
//! log) and checks what that path promises beyond not panicking: state it emits is finite and
//! not stamped after its arrival, a decoded message encodes back to the same bytes, a fused
//! track is finite, a ground point lies on the ground. `fuzz/` runs them under libFuzzer; the
//! corpus test replays the kept inputs in the ordinary test run.

mod logs;
mod mavlink_link;
pub mod payloads;
mod texts;

pub use logs::{flight_log, fuse_records, geolocate_requests};
pub use mavlink_link::{mavlink_frames, mavlink_messages};
pub use payloads::{bus_payload, operator_command};
pub use texts::config_file;

/// What a target does with one input.
pub type Target = fn(&[u8]);

/// Every target, by the name its corpus folder and fuzz binary have.
pub const TARGETS: &[(&str, Target)] = &[
    ("mavlink_frames", mavlink_frames),
    ("mavlink_messages", mavlink_messages),
    ("bus_payload", bus_payload),
    ("operator_command", operator_command),
    ("config_file", config_file),
    ("fuse_records", fuse_records),
    ("geolocate_requests", geolocate_requests),
    ("flight_log", flight_log),
];
