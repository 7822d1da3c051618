//! The simulator service: plays the world in real time, the camera on the frame topic and an
//! ArduPilot copter with a gimbal and a gripper over MAVLink 2, so that the real services run
//! against it unchanged. The world itself is `trackdrop-sim`, the camera `trackdrop-render`.

mod camera_out;
mod external;
pub mod follow;
pub mod link;
pub mod mav;
mod service;
mod truth;

pub use service::{run, Role, SimConfig, SimSummary};
