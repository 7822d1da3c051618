//! The planner's judgement without any bus: approach guidance onto the target's track and the
//! release decision (`decision`), the straight-line fit that gives it the target's velocity
//! (`target_fit`), and the signed bench release on the ground (`bench`). The planner service
//! is a loop around `decision::Planner::step`.

pub mod bench;
pub mod decision;
mod line;
pub mod service_config;
pub mod target_fit;
pub mod turn;
pub mod uav_velocity;
pub mod wander;
