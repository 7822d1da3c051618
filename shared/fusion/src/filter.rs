//! The paper's position filter (eqs 10-14, 20-22): the state is the target's position, the
//! control input is its velocity estimated from the filter's own recent states, and the noise
//! covariances are either constant (the KF baseline of Tab. 3) or set per observation from the
//! error model (DAC-KF).

use std::collections::VecDeque;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error_model::{ErrorModel, Features};
use crate::Observation;

/// Eq 20's constants. R' and Q' are these scalars times the identity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveNoise {
    pub lambda1_m2: f64,
    /// The exponent's alpha (not the view angle).
    pub alpha: f64,
    /// E_max of eq 20.
    pub max_error_m: f64,
    pub lambda2_m: f64,
    pub epsilon1_m2: f64,
    pub lambda3_m3: f64,
    pub lambda4_m_half: f64,
    pub epsilon2_m: f64,
}

impl Default for AdaptiveNoise {
    fn default() -> Self {
        Self {
            lambda1_m2: 1.0,
            alpha: 3.0,
            max_error_m: 5.0,
            lambda2_m: 0.5,
            epsilon1_m2: 0.01,
            lambda3_m3: 0.05,
            lambda4_m_half: 1.0,
            epsilon2_m: 0.1,
        }
    }
}

impl AdaptiveNoise {
    /// Eq 20: `(R'_k, Q'_k)` for an estimated observation error `e` (m).
    pub fn covariances(&self, e: f64) -> (f64, f64) {
        let r = self.lambda1_m2 * (1.0 - (-self.alpha * e / self.max_error_m).exp())
            + self.lambda2_m * e
            + self.epsilon1_m2;
        let q = self.lambda3_m3 / (e + self.lambda4_m_half * e.sqrt() + self.epsilon2_m);
        (r, q)
    }
}

/// Where the filter's noise covariances come from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Noise {
    /// The KF baseline: fixed R and Q (per axis, m^2).
    Constant {
        measurement_m2: f64,
        process_m2: f64,
    },
    /// DAC-KF: R'_k and Q'_k from the error model's estimate for each observation.
    Adaptive {
        model: ErrorModel,
        adaptation: AdaptiveNoise,
    },
    /// The Improved-KF of the paper's [17]: R grows with the observation distance and with
    /// the grazing of the line of sight. The ground error of an angular error delta is
    /// `delta * range / sin(alpha)`, with `range = h / sin(alpha)`, so
    /// `sigma = sigma_ref (range / range_ref) / sin(alpha)`.
    RangeScaled {
        sigma_at_reference_m: f64,
        reference_range_m: f64,
        process_m2: f64,
    },
}

impl Noise {
    /// `(R_k, Q_k)` per axis for an observation with these features.
    pub fn covariances(&self, features: &Features) -> (f64, f64) {
        match self {
            Noise::Constant {
                measurement_m2,
                process_m2,
            } => (*measurement_m2, *process_m2),
            Noise::Adaptive { model, adaptation } => {
                adaptation.covariances(model.estimate(features))
            }
            Noise::RangeScaled {
                sigma_at_reference_m,
                reference_range_m,
                process_m2,
            } => {
                let sin = features.los_elevation_rad.sin();
                let range = features.height_m / sin;
                let sigma = sigma_at_reference_m * (range / reference_range_m) / sin;
                (sigma * sigma, *process_m2)
            }
        }
    }
}

/// Eq 13: `u_k = (x_{k-1} - x_{k-n}) / (t_{k-1} - t_{k-n})` over the oldest state that is less
/// than `t_max` older than the newest.
#[derive(Debug, Clone)]
pub struct VelocityInput {
    max_window_ns: u64,
    states: VecDeque<(u64, Vector3<f64>)>,
}

impl VelocityInput {
    pub fn new(max_window_s: f64) -> Self {
        Self {
            max_window_ns: (max_window_s * 1e9) as u64,
            states: VecDeque::new(),
        }
    }

    pub fn push(&mut self, stamp_ns: u64, state: Vector3<f64>) {
        self.states.push_back((stamp_ns, state));
        while self
            .states
            .front()
            .is_some_and(|&(t, _)| stamp_ns - t >= self.max_window_ns)
        {
            self.states.pop_front();
        }
    }

    /// Zero until two states span a positive time.
    pub fn estimate(&self) -> Vector3<f64> {
        match (self.states.front(), self.states.back()) {
            (Some(&(t0, x0)), Some(&(t1, x1))) if t1 > t0 => (x1 - x0) / ((t1 - t0) as f64 * 1e-9),
            _ => Vector3::zeros(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StepError {
    #[error("observation at {stamp_ns} ns is not after the filter's last one ({last_ns} ns)")]
    OutOfOrder { stamp_ns: u64, last_ns: u64 },
    #[error("observation is not finite")]
    NotFinite,
    /// A filter that measures bearings got an observation without the camera's position.
    #[error("observation without the camera position, which this filter needs")]
    NoCamera,
    /// Farther from the prediction than the innovation gate allows: dropped, not fused.
    #[error("observation outside the innovation gate (NIS {nis:.1} > {gate:.1})")]
    OutsideGate { nis: f64, gate: f64 },
}

/// The outcome of a fused observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Update {
    /// Normalised innovation squared: chi-square with 3 degrees of freedom when consistent.
    pub nis: f64,
    /// The Kalman gain's diagonal value (all axes share it).
    pub gain: f64,
}

#[derive(Debug, Clone)]
pub struct PositionFilter {
    noise: Noise,
    gate_nis: f64,
    position: Vector3<f64>,
    covariance: Matrix3<f64>,
    last_ns: u64,
    input: VelocityInput,
}

/// Chi-square, 3 degrees of freedom, 99.9%: a consistent filter rejects one good observation in
/// a thousand.
pub const DEFAULT_GATE_NIS: f64 = 16.27;
/// Eq 13's t_max.
pub const DEFAULT_VELOCITY_WINDOW_S: f64 = 0.5;

/// No observation is worth less than this (a 100 km sigma): beyond it, features are garbage,
/// and the 3x3 determinants of the update would overflow.
const MAX_VARIANCE_M2: f64 = 1e10;

/// `(R, Q)` a Kalman update can use: R positive, Q not negative, both below the cap.
fn usable((r, q): (f64, f64)) -> Result<(f64, f64), StepError> {
    if r > 0.0 && q >= 0.0 && r <= MAX_VARIANCE_M2 && q <= MAX_VARIANCE_M2 {
        Ok((r, q))
    } else {
        Err(StepError::NotFinite)
    }
}

impl PositionFilter {
    /// Starts at the first observation, as uncertain as that observation; an observation
    /// whose point or noise is not a number (features at a grazing angle of 0, say) starts
    /// nothing, or the filter would be NaN from its first update on.
    pub fn new(noise: Noise, first: &Observation) -> Result<Self, StepError> {
        if !first.point_ned_m.iter().all(|v| v.is_finite()) {
            return Err(StepError::NotFinite);
        }
        let (r, _) = usable(noise.covariances(&first.features))?;
        let mut input = VelocityInput::new(DEFAULT_VELOCITY_WINDOW_S);
        input.push(first.stamp_ns, first.point_ned_m);
        Ok(Self {
            noise,
            gate_nis: DEFAULT_GATE_NIS,
            position: first.point_ned_m,
            covariance: Matrix3::identity() * r,
            last_ns: first.stamp_ns,
            input,
        })
    }

    pub fn with_gate(mut self, gate_nis: f64) -> Self {
        self.gate_nis = gate_nis;
        self
    }

    pub fn position(&self) -> Vector3<f64> {
        self.position
    }

    pub fn velocity(&self) -> Vector3<f64> {
        self.input.estimate()
    }

    pub fn covariance(&self) -> Matrix3<f64> {
        self.covariance
    }

    pub fn last_ns(&self) -> u64 {
        self.last_ns
    }

    /// Eq 14's prediction to `stamp_ns`, without changing the filter.
    pub fn predicted_at(&self, stamp_ns: u64) -> Vector3<f64> {
        let dt = stamp_ns.saturating_sub(self.last_ns) as f64 * 1e-9;
        self.position + self.input.estimate() * dt
    }

    /// Eqs 14, 21, 22: predict to the observation's time with `x + dt u`, `P + Q`, then fuse.
    /// An observation outside the gate leaves the filter as it was.
    pub fn step(&mut self, observation: &Observation) -> Result<Update, StepError> {
        let finite = observation.point_ned_m.iter().all(|v| v.is_finite());
        if !finite {
            return Err(StepError::NotFinite);
        }
        if observation.stamp_ns <= self.last_ns {
            return Err(StepError::OutOfOrder {
                stamp_ns: observation.stamp_ns,
                last_ns: self.last_ns,
            });
        }
        let (r, q) = usable(self.noise.covariances(&observation.features))?;
        let predicted = self.predicted_at(observation.stamp_ns);
        let predicted_cov = self.covariance + Matrix3::identity() * q;
        let innovation = observation.point_ned_m - predicted;
        let innovation_cov = predicted_cov + Matrix3::identity() * r;
        let inverse = innovation_cov.try_inverse().ok_or(StepError::NotFinite)?;
        let nis = (innovation.transpose() * inverse * innovation)[0];
        if nis > self.gate_nis {
            return Err(StepError::OutsideGate {
                nis,
                gate: self.gate_nis,
            });
        }
        let gain = predicted_cov * inverse;
        let identity = Matrix3::identity();
        let position = predicted + gain * innovation;
        // Joseph form: stays symmetric and positive definite whatever the rounding.
        let keep = identity - gain;
        let covariance =
            keep * predicted_cov * keep.transpose() + gain * (identity * r) * gain.transpose();
        if !(position
            .iter()
            .chain(covariance.iter())
            .all(|v| v.is_finite()))
        {
            return Err(StepError::NotFinite);
        }
        (self.position, self.covariance) = (position, covariance);
        self.last_ns = observation.stamp_ns;
        self.input.push(observation.stamp_ns, self.position);
        Ok(Update {
            nis,
            gain: gain[(0, 0)],
        })
    }
}

#[cfg(test)]
mod tests;
