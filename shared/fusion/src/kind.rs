//! The five filters of Tab. 3 behind one interface, chosen by config.

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::baselines::{Aukf, AukfConfig, Ekf, EkfConfig};
use crate::error_model::ErrorModel;
use crate::filter::{AdaptiveNoise, Noise, PositionFilter, StepError, Update};
use crate::Observation;

/// What the tracker needs of a filter.
pub trait TargetFilter {
    fn step(&mut self, observation: &Observation) -> Result<Update, StepError>;
    /// The position predicted at `stamp_ns`, without changing the filter.
    fn predicted_at(&self, stamp_ns: u64) -> Vector3<f64>;
    fn position(&self) -> Vector3<f64>;
    fn velocity(&self) -> Vector3<f64>;
    fn position_covariance(&self) -> Matrix3<f64>;
    fn last_ns(&self) -> u64;
}

/// A filter by name and parameters, as a config file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "filter", rename_all = "kebab-case", deny_unknown_fields)]
pub enum FilterSpec {
    DacKf {
        model: ErrorModel,
        adaptation: AdaptiveNoise,
    },
    Kf {
        measurement_m2: f64,
        process_m2: f64,
    },
    ImprovedKf {
        sigma_at_reference_m: f64,
        reference_range_m: f64,
        process_m2: f64,
    },
    Ekf(EkfConfig),
    Aukf(AukfConfig),
}

impl FilterSpec {
    pub fn name(&self) -> &'static str {
        match self {
            FilterSpec::DacKf { .. } => "DAC-KF",
            FilterSpec::Kf { .. } => "KF",
            FilterSpec::ImprovedKf { .. } => "Improved-KF",
            FilterSpec::Ekf(_) => "EKF",
            FilterSpec::Aukf(_) => "AUKF",
        }
    }

    /// A filter started at its first observation.
    pub fn start(&self, first: &Observation) -> Result<AnyFilter, StepError> {
        let position = |noise| Ok(AnyFilter::Position(PositionFilter::new(noise, first)));
        match *self {
            FilterSpec::DacKf { model, adaptation } => {
                position(Noise::Adaptive { model, adaptation })
            }
            FilterSpec::Kf {
                measurement_m2,
                process_m2,
            } => position(Noise::Constant {
                measurement_m2,
                process_m2,
            }),
            FilterSpec::ImprovedKf {
                sigma_at_reference_m,
                reference_range_m,
                process_m2,
            } => position(Noise::RangeScaled {
                sigma_at_reference_m,
                reference_range_m,
                process_m2,
            }),
            FilterSpec::Ekf(config) => Ok(AnyFilter::Ekf(Ekf::new(config, first)?)),
            FilterSpec::Aukf(config) => Ok(AnyFilter::Aukf(Aukf::new(config, first))),
        }
    }
}

#[derive(Debug, Clone)]
pub enum AnyFilter {
    Position(PositionFilter),
    Ekf(Ekf),
    Aukf(Aukf),
}

/// The constant-velocity filters' state seen as a target: `[n, e, v_n, v_e]` on the ground.
struct CvView {
    state: Vector4<f64>,
    covariance: Matrix4<f64>,
    down_m: f64,
    last_ns: u64,
}

impl CvView {
    fn of(filter: &AnyFilter) -> Option<Self> {
        let (state, covariance, down_m, last_ns) = match filter {
            AnyFilter::Position(_) => return None,
            AnyFilter::Ekf(f) => f.state(),
            AnyFilter::Aukf(f) => f.state(),
        };
        Some(Self {
            state,
            covariance,
            down_m,
            last_ns,
        })
    }

    fn position_at(&self, dt: f64) -> Vector3<f64> {
        Vector3::new(
            self.state[0] + self.state[2] * dt,
            self.state[1] + self.state[3] * dt,
            self.down_m,
        )
    }
}

impl TargetFilter for AnyFilter {
    fn step(&mut self, observation: &Observation) -> Result<Update, StepError> {
        match self {
            AnyFilter::Position(f) => f.step(observation),
            AnyFilter::Ekf(f) => f.step(observation),
            AnyFilter::Aukf(f) => f.step(observation),
        }
    }

    fn predicted_at(&self, stamp_ns: u64) -> Vector3<f64> {
        match (self, CvView::of(self)) {
            (AnyFilter::Position(f), _) => f.predicted_at(stamp_ns),
            (_, Some(cv)) => cv.position_at(stamp_ns.saturating_sub(cv.last_ns) as f64 * 1e-9),
            _ => unreachable!("every other filter has a constant-velocity state"),
        }
    }

    fn position(&self) -> Vector3<f64> {
        self.predicted_at(self.last_ns())
    }

    fn velocity(&self) -> Vector3<f64> {
        match (self, CvView::of(self)) {
            (AnyFilter::Position(f), _) => f.velocity(),
            (_, Some(cv)) => Vector3::new(cv.state[2], cv.state[3], 0.0),
            _ => unreachable!("every other filter has a constant-velocity state"),
        }
    }

    fn position_covariance(&self) -> Matrix3<f64> {
        match (self, CvView::of(self)) {
            (AnyFilter::Position(f), _) => f.covariance(),
            (_, Some(cv)) => {
                let mut p = Matrix3::zeros();
                p.fixed_view_mut::<2, 2>(0, 0)
                    .copy_from(&cv.covariance.fixed_view::<2, 2>(0, 0));
                p
            }
            _ => unreachable!("every other filter has a constant-velocity state"),
        }
    }

    fn last_ns(&self) -> u64 {
        match (self, CvView::of(self)) {
            (AnyFilter::Position(f), _) => f.last_ns(),
            (_, Some(cv)) => cv.last_ns,
            _ => unreachable!("every other filter has a constant-velocity state"),
        }
    }
}
