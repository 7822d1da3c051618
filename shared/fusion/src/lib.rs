//! Target fusion (paper 3.2): the data-driven error model (eqs 15-19), the adaptive-covariance
//! Kalman filter DAC-KF (eqs 13-14, 20-22) and its constant-covariance baseline, and the
//! candidate tracker of Algorithm 1.
//!
//! | paper | here |
//! |---|---|
//! | eqs 10-12, the Kalman filter | [`filter::PositionFilter`] |
//! | eqs 13-14, velocity input from past states over t_max | [`filter::VelocityInput`] |
//! | eqs 15-16, estimated observation error | [`error_model::ErrorModel::estimate`] |
//! | eq 19, least-squares fit | [`error_model::ErrorModel::fit`] |
//! | eq 20, adaptive R'_k and Q'_k | [`filter::AdaptiveNoise::covariances`] |
//! | eqs 21-22, DAC-KF | [`filter::PositionFilter`] with [`filter::Noise::Adaptive`] |
//! | Algorithm 1, candidates within D_max | [`tracker::Tracker`] |
//! | (ours) the error estimate as R_k in a constant-velocity filter | [`dac_cv::DacCv`] |
//! | (ours) the same R_k in a two-model IMM | [`dac_imm::DacImm`] |
//!
//! Pure: time comes in with each observation, nothing reads a clock or does I/O.

pub mod baselines;
mod config;
pub mod dac_cv;
pub mod dac_imm;
pub mod error_model;
pub mod filter;
mod kind;
pub mod messages;
pub mod records;
pub mod tracker;

pub use kind::{AnyFilter, FilterSpec, TargetFilter};

pub use config::FusionConfig;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// One geolocated observation, as the geolocator publishes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Exposure time of the frame, ns on the stack's clock.
    pub stamp_ns: u64,
    pub point_ned_m: Vector3<f64>,
    /// Where the camera was; filters that measure bearings (the EKF baseline) need it.
    #[serde(default)]
    pub camera_ned_m: Option<Vector3<f64>>,
    pub features: error_model::Features,
}
