//! DAC-CV, our variant of DAC-KF (not the paper's). Three changes, each for a measured reason
//! (docs/fusion.md):
//! - a constant-velocity state in place of the paper's position state with the velocity input
//!   of eq 13, which differences the filter's own states over at most t_max, so that velocity
//!   is as noisy as the positions it smooths and lags a manoeuvre by half the window;
//! - the error model's estimate Ê_k read as what it is, the expected size of a 2-D error,
//!   so R_k = s (2/pi) Ê_k^2 per axis (a Rayleigh error of mean Ê has that variance per
//!   axis), in place of eq 20's uncalibrated λ shape;
//! - a Huber-weighted update: an innovation beyond `robust_nis` inflates that observation's R
//!   by sqrt(NIS / robust_nis) (Huber's weight on the normalised residual), so one wild
//!   observation (a timing glitch at a fast slew) pulls the track less than its full error.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector4};
use serde::{Deserialize, Serialize};

use crate::baselines::{constant_velocity, elapsed_s, CvTrack, GATE_NIS_2DOF};
use crate::error_model::ErrorModel;
use crate::filter::{StepError, Update};
use crate::Observation;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DacCvConfig {
    /// Inline, or given by the fusion config's `error_model_file`.
    #[serde(default = "ErrorModel::unfitted")]
    pub model: ErrorModel,
    /// s in R_k = s (2/pi) Ê_k^2: 1 trusts the model's estimate as it is.
    pub measurement_scale: f64,
    /// The target's white acceleration noise density, m^2/s^3.
    pub acceleration_psd: f64,
    /// The NIS beyond which an observation is down-weighted (5.99: chi-square 95%, 2 dof);
    /// `None`, a plain Kalman update.
    pub robust_nis: Option<f64>,
}

impl Default for DacCvConfig {
    /// `eval fusion`'s tuning (docs/results.md), with a model that needs fitting for real use.
    fn default() -> Self {
        Self {
            model: ErrorModel::unfitted(),
            measurement_scale: 2.0,
            acceleration_psd: 0.1,
            robust_nis: Some(9.21),
        }
    }
}

#[derive(Debug, Clone)]
pub struct DacCv {
    config: DacCvConfig,
    track: CvTrack,
}

/// Ground position `[n, e]` out of `[n, e, v_n, v_e]`.
const MEASURE: Matrix2x4<f64> = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);

/// One constant-velocity Kalman step from `track` to an observation with per-axis noise `r`:
/// what DAC-CV does, and each model of DAC-IMM.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CvStep {
    pub state: Vector4<f64>,
    pub covariance: Matrix4<f64>,
    /// The innovation's NIS with the R given (before any Huber weighting).
    pub nis: f64,
    /// The Gaussian density of the innovation under this step's prediction: the likelihood an
    /// IMM weighs its models by.
    pub likelihood: f64,
    pub gain: f64,
}

/// The step, or why there is none: outside the 99.9% gate, or numbers that are not finite.
pub(crate) fn cv_step(
    track: &CvTrack,
    observation: &Observation,
    r: f64,
    acceleration_psd: f64,
    robust_nis: Option<f64>,
) -> Result<CvStep, StepError> {
    let dt = elapsed_s(observation, track.last_ns)?;
    if !(r.is_finite() && r > 0.0) {
        return Err(StepError::NotFinite);
    }
    let (f, q) = constant_velocity(dt, acceleration_psd);
    let predicted = f * track.state;
    let predicted_cov = f * track.covariance * f.transpose() + q;
    let innovation = observation.point_ned_m.xy() - MEASURE * predicted;
    let projected = MEASURE * predicted_cov * MEASURE.transpose();
    let nis_with = |r: f64| -> Result<(f64, Matrix2<f64>), StepError> {
        let s = projected + Matrix2::identity() * r;
        let s_inverse = s.try_inverse().ok_or(StepError::NotFinite)?;
        let nis = (innovation.transpose() * s_inverse * innovation)[0];
        if nis.is_finite() {
            Ok((nis, s_inverse))
        } else {
            Err(StepError::NotFinite)
        }
    };
    let (nis, mut s_inverse) = nis_with(r)?;
    if nis > GATE_NIS_2DOF {
        return Err(StepError::OutsideGate {
            nis,
            gate: GATE_NIS_2DOF,
        });
    }
    let likelihood = (-0.5 * nis).exp()
        / (std::f64::consts::TAU * (projected + Matrix2::identity() * r).determinant().sqrt());
    let mut r = r;
    if let Some(threshold) = robust_nis.filter(|&t| nis > t) {
        // Huber's weight k/|d| on the normalised residual d = sqrt(NIS), k = sqrt(t).
        r *= (nis / threshold).sqrt();
        s_inverse = nis_with(r)?.1;
    }
    let gain = predicted_cov * MEASURE.transpose() * s_inverse;
    let keep = Matrix4::identity() - gain * MEASURE;
    // Joseph form: stays symmetric and positive with R changing every step.
    let covariance =
        keep * predicted_cov * keep.transpose() + gain * Matrix2::identity() * r * gain.transpose();
    Ok(CvStep {
        state: predicted + gain * innovation,
        covariance,
        nis,
        likelihood,
        gain: gain[(0, 0)],
    })
}

/// `R_k = s (2/pi) Ê_k^2` per axis: the variance of a Rayleigh error whose mean is the
/// model's estimate, scaled by `s`.
pub(crate) fn measurement_m2(model: &ErrorModel, scale: f64, observation: &Observation) -> f64 {
    let estimated = model.estimate(&observation.features);
    scale * std::f64::consts::FRAC_2_PI * estimated * estimated
}

/// A constant-velocity track started at `first`, its position as uncertain as the model says
/// that observation is: how both variants begin.
pub(crate) fn start_track(
    model: &ErrorModel,
    scale: f64,
    first: &Observation,
) -> Result<CvTrack, StepError> {
    let r = measurement_m2(model, scale, first);
    if r.is_finite() && r > 0.0 {
        Ok(CvTrack::start(first, r))
    } else {
        Err(StepError::NotFinite)
    }
}

impl DacCv {
    fn r(&self, observation: &Observation) -> f64 {
        measurement_m2(
            &self.config.model,
            self.config.measurement_scale,
            observation,
        )
    }

    pub fn new(config: DacCvConfig, first: &Observation) -> Result<Self, StepError> {
        Ok(Self {
            track: start_track(&config.model, config.measurement_scale, first)?,
            config,
        })
    }

    pub fn step(&mut self, observation: &Observation) -> Result<Update, StepError> {
        let step = cv_step(
            &self.track,
            observation,
            self.r(observation),
            self.config.acceleration_psd,
            self.config.robust_nis,
        )?;
        self.track.commit(step.state, step.covariance, observation);
        Ok(Update {
            nis: step.nis,
            gain: step.gain,
        })
    }

    pub fn track(&self) -> &CvTrack {
        &self.track
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Vector2, Vector3};

    use super::*;
    use crate::baselines::linear_cv_step;
    use crate::error_model::{Features, ModelForm};

    fn observation(stamp_ns: u64, n: f64, e: f64, gimbal_rate_rad_s: f64) -> Observation {
        Observation {
            stamp_ns,
            point_ned_m: Vector3::new(n, e, 0.0),
            camera_ned_m: Some(Vector3::new(0.0, 0.0, -80.0)),
            features: Features {
                height_m: 80.0,
                los_elevation_rad: 1.0,
                gimbal_rate_rad_s,
                ..Default::default()
            },
        }
    }

    fn config(coefficients: [f64; 4]) -> DacCvConfig {
        DacCvConfig {
            model: ErrorModel {
                form: ModelForm::Eq15,
                coefficients,
                floor_m: 0.05,
            },
            measurement_scale: 1.0,
            acceleration_psd: 0.4,
            robust_nis: None,
        }
    }

    /// A filter that has followed a target standing at the origin for 2 s, then sees one
    /// observation `jump_m` north with the given gimbal rate: how far that one moves it north.
    fn pulled_by(config: DacCvConfig, gimbal_rate: f64, jump_m: f64) -> f64 {
        let mut filter = DacCv::new(config, &observation(0, 0.0, 0.0, 0.0)).unwrap();
        for k in 1..20u64 {
            filter
                .step(&observation(k * 100_000_000, 0.0, 0.0, 0.0))
                .unwrap();
        }
        let before = filter.track().state.x;
        filter
            .step(&observation(20 * 100_000_000, jump_m, 0.0, gimbal_rate))
            .unwrap();
        filter.track().state.x - before
    }

    /// With a model that gives every observation the same error, DAC-CV is the textbook
    /// constant-velocity KF with that R.
    #[test]
    fn with_a_constant_error_estimate_it_is_the_linear_cv_kalman_filter() {
        let config = config([0.0, 0.0, 0.0, 0.3]);
        let r = 0.3 * 0.3 * 2.0 / std::f64::consts::PI;
        let first = observation(0, 1.0, 2.0, 0.0);
        let mut filter = DacCv::new(config, &first).unwrap();
        let mut x = Vector4::new(1.0, 2.0, 0.0, 0.0);
        let mut p = Matrix4::from_diagonal(&Vector4::new(r, r, 4.0, 4.0));
        for k in 1..50u64 {
            let t = k as f64 * 0.1;
            let z = Vector2::new(1.0 + 1.5 * t + 0.1 * (k as f64).sin(), 2.0 - 0.5 * t);
            filter
                .step(&observation(k * 100_000_000, z.x, z.y, 0.0))
                .unwrap();
            linear_cv_step(&mut x, &mut p, z, 0.1, 0.4, r);
            assert!((filter.track().state - x).norm() < 1e-9, "step {k}");
            assert!((filter.track().covariance - p).norm() < 1e-9, "step {k}");
        }
    }

    /// An observation the model expects to be worse moves the estimate less.
    #[test]
    fn an_observation_with_a_larger_estimated_error_weighs_less() {
        // Ê = 0.1 m calm, 0.1 + 0.001 * 0.5 * 80 / tan(1) = 0.126 m slewing: R 1.6 times.
        let config = config([0.0, 0.001, 0.0, 0.1]);
        let (calm, slewing) = (pulled_by(config, 0.0, 0.1), pulled_by(config, 0.5, 0.1));
        assert!(calm > 1.2 * slewing, "calm {calm}, slewing {slewing}");
    }

    /// The Huber weight: an innovation of NIS n beyond the threshold t sees R sqrt(n/t) larger,
    /// checked against the plain update with that R done by hand.
    #[test]
    fn a_wild_observation_pulls_a_robust_filter_by_a_bounded_amount() {
        let plain = config([0.0, 0.0, 0.0, 0.3]);
        let robust = DacCvConfig {
            robust_nis: Some(5.99),
            ..plain
        };
        let (pulled_plain, pulled_robust) =
            (pulled_by(plain, 0.0, 1.0), pulled_by(robust, 0.0, 1.0));
        assert!(
            pulled_robust < 0.9 * pulled_plain,
            "{pulled_robust} vs {pulled_plain}"
        );
        // The same step by hand: the converged covariance, the innovation (1, 0), R inflated.
        let mut filter = DacCv::new(plain, &observation(0, 0.0, 0.0, 0.0)).unwrap();
        for k in 1..20u64 {
            filter
                .step(&observation(k * 100_000_000, 0.0, 0.0, 0.0))
                .unwrap();
        }
        let (f, q) = constant_velocity(0.1, plain.acceleration_psd);
        let p = f * filter.track().covariance * f.transpose() + q;
        let x = f * filter.track().state;
        let r = 0.3 * 0.3 * 2.0 / std::f64::consts::PI;
        let s = p.fixed_view::<2, 2>(0, 0) + Matrix2::identity() * r;
        let innovation = Vector2::new(1.0, 0.0) - x.fixed_rows::<2>(0);
        let nis = (innovation.transpose() * s.try_inverse().unwrap() * innovation)[0];
        assert!(nis > 5.99 && nis < GATE_NIS_2DOF, "nis {nis}");
        let inflated = p.fixed_view::<2, 2>(0, 0) + Matrix2::identity() * (r * (nis / 5.99).sqrt());
        let gain = p * MEASURE.transpose() * inflated.try_inverse().unwrap();
        let expected = (gain * innovation)[0];
        assert!(
            (pulled_robust - expected).abs() < 1e-9,
            "{pulled_robust} vs {expected}"
        );
    }
}
