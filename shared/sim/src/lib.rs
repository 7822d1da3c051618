//! The simulator's library part: a world of a multirotor, a yaw-pitch gimbal, a scripted ground
//! target, wind and a payload, with the sensors that report on it ([`world`]); the autopilot's
//! behaviour without its protocol ([`autopilot`]); scenario files and a fast in-process runner
//! ([`scenario`]); and the measurement-level observation simulator that feeds the fusion
//! evaluation without rendering ([`observations`]). The camera renderer (OpenCV) is the
//! `trackdrop-render` crate, the MAVLink face is the `trackdrop-sim` service.

pub mod autopilot;
pub mod battery;
pub mod mount;
pub mod observations;
pub mod pace;
pub mod payload;
pub mod scenario;
pub mod scene;
pub mod script;
pub mod sensors;
pub mod target;
pub mod track;
pub mod vehicle;
pub mod wind;
pub mod world;
