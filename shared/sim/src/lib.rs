//! The simulator's library part. So far: scripted target motion and the measurement-level
//! observation simulator, which produces geolocated observations with known true errors, fast
//! and deterministically, for the fusion evaluation (the rendering camera and the MAVLink
//! autopilot are the simulator issue's other parts).

pub mod observations;
pub mod target;
