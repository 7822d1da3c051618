//! Wind: a steady mean plus gusts as a first-order Gauss-Markov process per axis, so that the
//! gust has a given standard deviation and correlation time whatever the step length.

use nalgebra::Vector3;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindModel {
    pub mean_ned_m_s: Vector3<f64>,
    /// Steady-state one-sigma of the gust, per axis (vertical at a third of it).
    pub gust_sigma_m_s: f64,
    pub gust_time_constant_s: f64,
}

impl Default for WindModel {
    fn default() -> Self {
        Self {
            mean_ned_m_s: Vector3::zeros(),
            gust_sigma_m_s: 0.0,
            gust_time_constant_s: 2.0,
        }
    }
}

impl WindModel {
    /// The gust after `dt_s`: the exact discretisation of the process.
    pub fn step_gust(&self, gust: &Vector3<f64>, dt_s: f64, rng: &mut impl Rng) -> Vector3<f64> {
        let keep = (-dt_s / self.gust_time_constant_s).exp();
        let spread = self.gust_sigma_m_s * (1.0 - keep * keep).sqrt();
        let mut z = || -> f64 { StandardNormal.sample(rng) };
        let fresh = Vector3::new(z(), z(), z() / 3.0) * spread;
        gust * keep + fresh
    }

    pub fn at(&self, gust: &Vector3<f64>) -> Vector3<f64> {
        self.mean_ned_m_s + gust
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn the_gust_has_its_sigma_and_correlation_time() {
        let model = WindModel {
            gust_sigma_m_s: 2.0,
            gust_time_constant_s: 1.0,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let dt = 0.05;
        let mut gust = Vector3::zeros();
        let (mut sum2, mut lag, mut n) = (0.0, 0.0, 0.0);
        // The autocorrelation at one time constant of a Gauss-Markov process is e^-1.
        let shift = (1.0 / dt) as usize;
        let mut history = Vec::new();
        for k in 0..200_000 {
            gust = model.step_gust(&gust, dt, &mut rng);
            history.push(gust.x);
            if k > shift {
                sum2 += gust.x * gust.x;
                lag += gust.x * history[k - shift];
                n += 1.0;
            }
        }
        let variance = sum2 / n;
        assert!((variance.sqrt() - 2.0).abs() < 0.1, "{}", variance.sqrt());
        assert!((lag / n / variance - (-1f64).exp()).abs() < 0.05);
    }
}
