//! Gimbal control on the tracking plane (paper 4, eqs 23-29), its baselines, and a servo model.
//!
//! | paper | here |
//! |---|---|
//! | eq 23, the gimbal's point on the tracking plane | [`TrackingPlane::point`] |
//! | eq 24, its Jacobian | [`TrackingPlane::jacobian`] |
//! | eq 25, plane velocity from joint rates | [`TrackingPlane::velocity`] |
//! | eqs 26-27, feedforward-proportional velocity with speed saturation | [`DampedJacobian::desired_velocity`] |
//! | eqs 28-29, damped least-squares inversion and rate saturation | [`DampedJacobian::command`] |
//! | the paper's [12], PD angle tracking (baseline) | [`PdAngle`] |
//! | the undamped pseudo-inverse (baseline) | [`DampedJacobian::undamped`] |
//! | P_target and V_target of eq 26 from a track and the pose | [`projection::project`] |
//!
//! Convention (the design brief's, not the paper's axes): yaw gamma about the gimbal base's z
//! axis (down), tilt theta from nadir. The gimbal's point on the plane L below the base is
//! `L tan(theta) [cos(gamma), sin(gamma)]` in the base's forward/right axes; eq 24's determinant
//! and singularity carry over: `det J = -L^2 tan(theta) / cos^2(theta)`, zero at nadir.

mod controllers;
mod plane;
pub mod projection;
pub mod scenario;
mod servo;

pub use controllers::{Controller, ControllerKind, DampedJacobian, PdAngle, Rates, TrackingInput};
pub use plane::{GimbalJoints, TrackingPlane};
pub use servo::{ServoModel, ServoState};
