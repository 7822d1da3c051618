//! DAC-IMM, our second variant (not the paper's): DAC-CV's per-observation R_k from the error
//! model, in an interacting-multiple-model filter of two constant-velocity models, a quiet one
//! for a target that holds its course and a manoeuvring one with a larger acceleration noise.
//! One constant-velocity model has to choose between smoothing a straight target and following
//! a weaving one (docs/results.md: DAC-CV's tuning chose the quiet side and lagged the weave);
//! the IMM weighs the two by how well each predicted the last observation (Blom and
//! Bar-Shalom's IMM: mixing, model-matched updates, model probabilities, combination).

use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};

use crate::baselines::CvTrack;
use crate::dac_cv::{cv_step, measurement_m2, start_track, CvStep};
use crate::error_model::ErrorModel;
use crate::filter::{StepError, Update};
use crate::Observation;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DacImmConfig {
    /// Inline, or given by the fusion config's `error_model_file`.
    #[serde(default = "ErrorModel::unfitted")]
    pub model: ErrorModel,
    /// s in R_k = s (2/pi) Ê_k^2, as DAC-CV.
    pub measurement_scale: f64,
    /// Acceleration noise density of the quiet model and of the manoeuvring one, m^2/s^3.
    pub quiet_psd: f64,
    pub manoeuvre_psd: f64,
    /// The probability that the target keeps its mode from one observation to the next.
    pub stay_probability: f64,
    /// DAC-CV's Huber weighting in both models' updates; `None`, plain updates.
    pub robust_nis: Option<f64>,
}

impl Default for DacImmConfig {
    /// `eval fusion`'s tuning (docs/results.md), with a model that needs fitting for real use.
    fn default() -> Self {
        Self {
            model: ErrorModel::unfitted(),
            measurement_scale: 2.0,
            quiet_psd: 0.02,
            manoeuvre_psd: 2.0,
            stay_probability: 0.97,
            robust_nis: Some(5.99),
        }
    }
}

#[derive(Debug, Clone)]
pub struct DacImm {
    config: DacImmConfig,
    /// The quiet model, then the manoeuvring one.
    models: [CvTrack; 2],
    probabilities: [f64; 2],
    /// The models combined: what the tracker and the planner see.
    combined: CvTrack,
}

/// A model probability never falls below this, so that the other model can always come back.
const MIN_PROBABILITY: f64 = 1e-6;

impl DacImm {
    pub fn new(config: DacImmConfig, first: &Observation) -> Result<Self, StepError> {
        let track = start_track(&config.model, config.measurement_scale, first)?;
        Ok(Self {
            config,
            models: [track.clone(), track.clone()],
            probabilities: [0.5, 0.5],
            combined: track,
        })
    }

    fn psd(&self, model: usize) -> f64 {
        [self.config.quiet_psd, self.config.manoeuvre_psd][model]
    }

    /// The IMM's mixing: each model starts this step from the blend of both that the
    /// transition probabilities and the current model probabilities give it; with the
    /// probability of each model before the observation.
    fn mixed(&self) -> ([CvTrack; 2], [f64; 2]) {
        let p = self.config.stay_probability;
        let transition = [[p, 1.0 - p], [1.0 - p, p]];
        let prior: [f64; 2] = std::array::from_fn(|j| {
            (0..2)
                .map(|i| transition[i][j] * self.probabilities[i])
                .sum()
        });
        let mixed = std::array::from_fn(|j| {
            let weights =
                std::array::from_fn(|i| transition[i][j] * self.probabilities[i] / prior[j]);
            combine(&self.models, &weights)
        });
        (mixed, prior)
    }

    pub fn step(&mut self, observation: &Observation) -> Result<Update, StepError> {
        let r = measurement_m2(
            &self.config.model,
            self.config.measurement_scale,
            observation,
        );
        let (mixed, prior) = self.mixed();
        let [quiet, manoeuvre] = std::array::from_fn(|j| {
            cv_step(
                &mixed[j],
                observation,
                r,
                self.psd(j),
                self.config.robust_nis,
            )
        });
        // Refused only if both models refuse it (a manoeuvre is exactly when the quiet model's
        // gate is too tight); a model that refuses takes the other's update, with no weight.
        let unlikely = |s: CvStep| CvStep {
            likelihood: 0.0,
            ..s
        };
        let steps = match (quiet, manoeuvre) {
            (Err(e), Err(_)) => return Err(e),
            (Ok(q), Ok(m)) => [q, m],
            (Ok(q), Err(_)) => [q, unlikely(q)],
            (Err(_), Ok(m)) => [unlikely(m), m],
        };
        let weighted: [f64; 2] = std::array::from_fn(|j| steps[j].likelihood * prior[j]);
        let total: f64 = weighted.iter().sum();
        if !(total.is_finite() && total > 0.0) {
            return Err(StepError::NotFinite);
        }
        let floored = weighted.map(|w| (w / total).max(MIN_PROBABILITY));
        let sum: f64 = floored.iter().sum();
        self.probabilities = floored.map(|p| p / sum);
        for (model, (start, step)) in self.models.iter_mut().zip(mixed.iter().zip(&steps)) {
            *model = start.clone();
            model.commit(step.state, step.covariance, observation);
        }
        self.combined = combine(&self.models, &self.probabilities);
        Ok(Update {
            nis: steps[0].nis.min(steps[1].nis),
            gain: steps[0].gain * self.probabilities[0] + steps[1].gain * self.probabilities[1],
        })
    }

    pub fn track(&self) -> &CvTrack {
        &self.combined
    }

    /// The quiet model's probability, then the manoeuvring one's.
    pub fn probabilities(&self) -> [f64; 2] {
        self.probabilities
    }
}

/// The weighted blend of the models' states and covariances, with the spread of the states
/// added to the covariance (both models share their time and ground).
fn combine(models: &[CvTrack; 2], weights: &[f64; 2]) -> CvTrack {
    let mean: Vector4<f64> = models.iter().zip(weights).map(|(m, w)| m.state * *w).sum();
    let covariance: Matrix4<f64> = models
        .iter()
        .zip(weights)
        .map(|(m, w)| {
            let d = m.state - mean;
            (m.covariance + d * d.transpose()) * *w
        })
        .sum();
    CvTrack {
        state: mean,
        covariance,
        ..models[0].clone()
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::dac_cv::{DacCv, DacCvConfig};
    use crate::error_model::Features;

    fn observation(t: f64, n: f64, e: f64) -> Observation {
        Observation {
            stamp_ns: (t * 1e9).round() as u64,
            point_ned_m: Vector3::new(n, e, 0.0),
            camera_ned_m: Some(Vector3::new(0.0, 0.0, -80.0)),
            features: Features {
                height_m: 80.0,
                los_elevation_rad: 1.0,
                ..Default::default()
            },
        }
    }

    fn model() -> ErrorModel {
        ErrorModel::constant(0.2)
    }

    fn imm(quiet_psd: f64, manoeuvre_psd: f64) -> DacImmConfig {
        DacImmConfig {
            model: model(),
            measurement_scale: 1.0,
            quiet_psd,
            manoeuvre_psd,
            stay_probability: 0.95,
            robust_nis: None,
        }
    }

    /// Two identical models mix into themselves: the IMM is the single filter.
    #[test]
    fn with_two_identical_models_it_is_dac_cv() {
        let single = DacCvConfig {
            model: model(),
            measurement_scale: 1.0,
            acceleration_psd: 0.7,
            robust_nis: None,
        };
        let first = observation(0.0, 1.0, 2.0);
        let mut cv = DacCv::new(single, &first).unwrap();
        let mut both = DacImm::new(imm(0.7, 0.7), &first).unwrap();
        for k in 1..60 {
            let t = f64::from(k) * 0.1;
            let o = observation(t, 1.0 + t + 0.1 * f64::from(k).sin(), 2.0 - 0.3 * t);
            cv.step(&o).unwrap();
            both.step(&o).unwrap();
            assert!((cv.track().state - both.track().state).norm() < 1e-9);
            assert!((cv.track().covariance - both.track().covariance).norm() < 1e-9);
            assert!((both.probabilities()[0] - 0.5).abs() < 1e-12);
        }
    }

    /// Straight for 10 s, then a hard turn: the manoeuvring model takes over around the turn and
    /// the IMM follows it more closely than the quiet model alone; back on a straight line the
    /// quiet model takes over again.
    #[test]
    fn the_manoeuvring_model_takes_over_in_a_turn_and_hands_back_after() {
        // 2 m/s north, a quarter turn of radius 2 m to the east (2 m/s^2 for 1.6 s), 2 m/s east.
        let turn_s = std::f64::consts::FRAC_PI_2 * 2.0 / 2.0;
        let truth = |t: f64| -> (f64, f64) {
            if t < 10.0 {
                (2.0 * t, 0.0)
            } else if t < 10.0 + turn_s {
                let a = (t - 10.0) / turn_s * std::f64::consts::FRAC_PI_2;
                (20.0 + 2.0 * a.sin(), 2.0 * (1.0 - a.cos()))
            } else {
                (22.0, 2.0 + 2.0 * (t - 10.0 - turn_s))
            }
        };
        let quiet = DacCvConfig {
            model: model(),
            measurement_scale: 1.0,
            acceleration_psd: 0.05,
            robust_nis: None,
        };
        let first = observation(0.0, 0.0, 0.0);
        let mut alone = DacCv::new(quiet, &first).unwrap();
        let mut imm = DacImm::new(imm(0.05, 5.0), &first).unwrap();
        let (mut worst_alone, mut worst_imm, mut manoeuvre_in_turn) = (0.0f64, 0.0f64, 0.0f64);
        for k in 1..250 {
            let t = f64::from(k) * 0.1;
            let (n, e) = truth(t);
            let o = observation(t, n, e);
            let error = |track: &CvTrack| (track.state.x - n).hypot(track.state.y - e);
            if alone.step(&o).is_ok() {
                worst_alone = worst_alone.max(error(alone.track()));
            }
            imm.step(&o).unwrap();
            worst_imm = worst_imm.max(error(imm.track()));
            if (10.0..12.0).contains(&t) {
                manoeuvre_in_turn = manoeuvre_in_turn.max(imm.probabilities()[1]);
            }
        }
        assert!(manoeuvre_in_turn > 0.5, "{manoeuvre_in_turn}");
        assert!(imm.probabilities()[0] > 0.8, "{:?}", imm.probabilities());
        assert!(
            worst_imm < 0.5 * worst_alone,
            "{worst_imm} vs {worst_alone}"
        );
    }
}
