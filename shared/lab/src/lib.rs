//! The lab: the evaluations whose figures docs/results.md reports, as a library. Each
//! evaluation returns a typed report that serializes as JSON and displays as the tables the
//! `trackdrop eval` commands print; the plots go to the folder it is given.
//!
//! - [`ballistics`]: time of fall, closed form vs RK4, the miss caused by each error source.
//! - [`gimbal`]: the paper's 5.2 tracking-plane scenarios for three controllers.
//! - [`fusion`]: the paper's 5.1 protocol (error model, Tab. 3) on simulated and rendered
//!   observations.
//! - [`drops`]: Monte Carlo of whole engagements ([`campaign`]) in-process, with the library
//!   code the services run, over the cores ([`parallel`]).
//! - [`envelope`]: the same engagements over a grid of heights, target motions and winds.

pub mod ballistics;
pub mod campaign;
pub mod drops;
pub mod envelope;
mod error;
pub mod fusion;
pub mod gimbal;
pub mod inputs;
pub mod outcomes;
pub mod parallel;
mod plot;
pub mod rendered;
pub mod sensing;

pub use error::LabError;
