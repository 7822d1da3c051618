//! The five filters of Tab. 3, and our DAC-CV and DAC-IMM variants, behind one interface,
//! chosen by config.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use trackdrop_config::{require, require_non_negative, require_positive as positive, Invalid};

use crate::baselines::{Aukf, AukfConfig, CvTrack, Ekf, EkfConfig};
use crate::dac_cv::{DacCv, DacCvConfig};
use crate::dac_imm::{DacImm, DacImmConfig};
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
    /// Not the paper's: the error estimate as R in a constant-velocity filter (docs/fusion.md).
    DacCv(DacCvConfig),
    /// Not the paper's: DAC-CV's R_k in a two-model IMM (docs/fusion.md).
    DacImm(DacImmConfig),
}

fn probability(key: &str, p: f64) -> Result<(), Invalid> {
    require(p > 0.0 && p < 1.0, key, p, "must be between 0 and 1")
}

fn model(model: &ErrorModel) -> Result<(), Invalid> {
    require(
        model.coefficients.iter().all(|c| c.is_finite()),
        "model.coefficients",
        model.coefficients,
        "must be finite",
    )?;
    positive(&[("model.floor_m", model.floor_m)])
}

impl FilterSpec {
    /// Says which setting makes no sense (a negative noise, a probability above 1...), before
    /// the filter would refuse every observation as not finite.
    pub fn validate(&self) -> Result<(), Invalid> {
        let robust = |t: Option<f64>| t.map_or(Ok(()), |t| positive(&[("robust_nis", t)]));
        match self {
            FilterSpec::DacKf {
                model: m,
                adaptation: a,
            } => {
                model(m)?;
                positive(&[
                    ("adaptation.alpha", a.alpha),
                    ("adaptation.max_error_m", a.max_error_m),
                    ("adaptation.epsilon1_m2", a.epsilon1_m2),
                    ("adaptation.epsilon2_m", a.epsilon2_m),
                ])?;
                require_non_negative(&[
                    ("adaptation.lambda1_m2", a.lambda1_m2),
                    ("adaptation.lambda2_m", a.lambda2_m),
                    ("adaptation.lambda3_m3", a.lambda3_m3),
                    ("adaptation.lambda4_m_half", a.lambda4_m_half),
                ])
            }
            FilterSpec::Kf {
                measurement_m2,
                process_m2,
            } => positive(&[
                ("measurement_m2", *measurement_m2),
                ("process_m2", *process_m2),
            ]),
            FilterSpec::ImprovedKf {
                sigma_at_reference_m,
                reference_range_m,
                process_m2,
            } => positive(&[
                ("sigma_at_reference_m", *sigma_at_reference_m),
                ("reference_range_m", *reference_range_m),
                ("process_m2", *process_m2),
            ]),
            FilterSpec::Ekf(c) => positive(&[
                ("los_sigma_rad", c.los_sigma_rad),
                ("acceleration_psd", c.acceleration_psd),
            ]),
            FilterSpec::Aukf(c) => {
                positive(&[
                    ("initial_measurement_m2", c.initial_measurement_m2),
                    ("acceleration_psd", c.acceleration_psd),
                ])?;
                c.forgetting
                    .map_or(Ok(()), |b| probability("forgetting", b))
            }
            FilterSpec::DacCv(c) => {
                model(&c.model)?;
                positive(&[
                    ("measurement_scale", c.measurement_scale),
                    ("acceleration_psd", c.acceleration_psd),
                ])?;
                robust(c.robust_nis)
            }
            FilterSpec::DacImm(c) => {
                model(&c.model)?;
                positive(&[
                    ("measurement_scale", c.measurement_scale),
                    ("quiet_psd", c.quiet_psd),
                    ("manoeuvre_psd", c.manoeuvre_psd),
                ])?;
                probability("stay_probability", c.stay_probability)?;
                robust(c.robust_nis)
            }
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            FilterSpec::DacKf { .. } => "DAC-KF",
            FilterSpec::Kf { .. } => "KF",
            FilterSpec::ImprovedKf { .. } => "Improved-KF",
            FilterSpec::Ekf(_) => "EKF",
            FilterSpec::Aukf(_) => "AUKF",
            FilterSpec::DacCv(_) => "DAC-CV",
            FilterSpec::DacImm(_) => "DAC-IMM",
        }
    }

    /// A filter started at its first observation.
    pub fn start(&self, first: &Observation) -> Result<AnyFilter, StepError> {
        let position = |noise| PositionFilter::new(noise, first).map(AnyFilter::Position);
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
            FilterSpec::DacCv(config) => Ok(AnyFilter::DacCv(DacCv::new(config, first)?)),
            FilterSpec::DacImm(config) => {
                Ok(AnyFilter::DacImm(Box::new(DacImm::new(config, first)?)))
            }
        }
    }
}

#[derive(Debug, Clone)]
pub enum AnyFilter {
    Position(PositionFilter),
    Ekf(Ekf),
    Aukf(Aukf),
    DacCv(DacCv),
    DacImm(Box<DacImm>),
}

impl AnyFilter {
    /// The constant-velocity filters' track; `None` for the position filters.
    fn cv(&self) -> Option<&CvTrack> {
        match self {
            AnyFilter::Position(_) => None,
            AnyFilter::Ekf(f) => Some(f.track()),
            AnyFilter::Aukf(f) => Some(f.track()),
            AnyFilter::DacCv(f) => Some(f.track()),
            AnyFilter::DacImm(f) => Some(f.track()),
        }
    }
}

impl CvTrack {
    fn position_at(&self, dt: f64) -> Vector3<f64> {
        Vector3::new(
            self.state[0] + self.state[2] * dt,
            self.state[1] + self.state[3] * dt,
            self.ground_down_m,
        )
    }
}

impl TargetFilter for AnyFilter {
    fn step(&mut self, observation: &Observation) -> Result<Update, StepError> {
        match self {
            AnyFilter::Position(f) => f.step(observation),
            AnyFilter::Ekf(f) => f.step(observation),
            AnyFilter::Aukf(f) => f.step(observation),
            AnyFilter::DacCv(f) => f.step(observation),
            AnyFilter::DacImm(f) => f.step(observation),
        }
    }

    fn predicted_at(&self, stamp_ns: u64) -> Vector3<f64> {
        match (self, self.cv()) {
            (AnyFilter::Position(f), _) => f.predicted_at(stamp_ns),
            (_, Some(cv)) => cv.position_at(stamp_ns.saturating_sub(cv.last_ns) as f64 * 1e-9),
            _ => unreachable!("every other filter has a constant-velocity state"),
        }
    }

    fn position(&self) -> Vector3<f64> {
        self.predicted_at(self.last_ns())
    }

    fn velocity(&self) -> Vector3<f64> {
        match (self, self.cv()) {
            (AnyFilter::Position(f), _) => f.velocity(),
            (_, Some(cv)) => Vector3::new(cv.state[2], cv.state[3], 0.0),
            _ => unreachable!("every other filter has a constant-velocity state"),
        }
    }

    fn position_covariance(&self) -> Matrix3<f64> {
        match (self, self.cv()) {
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
        match (self, self.cv()) {
            (AnyFilter::Position(f), _) => f.last_ns(),
            (_, Some(cv)) => cv.last_ns,
            _ => unreachable!("every other filter has a constant-velocity state"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dac_imm::DacImmConfig;

    #[test]
    fn settings_that_make_no_sense_are_named() {
        let cases = [
            (
                FilterSpec::Kf {
                    measurement_m2: -1.0,
                    process_m2: 0.1,
                },
                "measurement_m2: -1.0 must be a positive number",
            ),
            (
                FilterSpec::DacImm(DacImmConfig {
                    stay_probability: 1.5,
                    ..Default::default()
                }),
                "stay_probability: 1.5 must be between 0 and 1",
            ),
            (
                FilterSpec::DacCv(DacCvConfig {
                    robust_nis: Some(0.0),
                    ..Default::default()
                }),
                "robust_nis: 0.0 must be a positive number",
            ),
            (
                FilterSpec::Aukf(AukfConfig {
                    acceleration_psd: f64::NAN,
                    ..Default::default()
                }),
                "acceleration_psd: NaN must be a positive number",
            ),
        ];
        for (spec, expected) in cases {
            let error = spec.validate().unwrap_err().to_string();
            assert!(error.contains(expected), "{error}");
        }
        for good in [
            FilterSpec::DacCv(DacCvConfig::default()),
            FilterSpec::DacImm(DacImmConfig::default()),
            FilterSpec::Ekf(EkfConfig::default()),
        ] {
            good.validate().unwrap();
        }
    }
}
