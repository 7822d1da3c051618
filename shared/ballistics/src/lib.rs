//! Release ballistics (paper 2.2, eqs 1-3): where a released payload lands, when to release it
//! so that it lands on a moving target, and how far the impacts scatter.
//!
//! | paper | here |
//! |---|---|
//! | eq 1, the payload's motion with gravity and linear drag | [`Environment::acceleration`], in closed form [`closed_form::state_at`] |
//! | eq 1 with quadratic drag, or as a check of the closed form | [`integrate::rk4_until_ground`] |
//! | t_f, "numerically obtained by integrating eq 1" | [`fall::impact`] |
//! | eq 2, the target's predicted position | [`release::Target::at`] |
//! | eq 3, the release that minimises the miss | [`release::solve`] |
//! | (ours) predicted dispersion, CEP50 and R95 | [`dispersion::dispersion`] |
//!
//! Frames: local NED in metres, z down, so gravity adds `+g` to the vertical velocity; wind
//! enters the drag as `-k (v - w)`. Time in seconds from "now".

pub mod closed_form;
pub mod dispersion;
pub mod fall;
pub mod integrate;
mod model;
pub mod release;

pub use model::{Drag, Environment, PayloadState, STANDARD_GRAVITY_M_S2};
pub use nalgebra::Vector3;
