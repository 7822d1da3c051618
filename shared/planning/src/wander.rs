//! The slow error of the position the target is located from. A GNSS position wanders (a bias
//! that changes over tens of seconds; the simulator's is first-order Gauss-Markov, 0.3 m
//! over 60 s), and every sample of the target's track is located from the UAV's position as
//! it was then. A bias shared by the samples and the UAV now cancels; what changed over the
//! fit's window does not, and the line takes it for the target's own motion: over the 3 s
//! window a drift of 0.03 m/s, carried 3.5 s to the impact. The residuals cannot show it
//! (it is smooth), so its variance is computed from the wander's model.

use serde::{Deserialize, Serialize};

/// A first-order Gauss-Markov error per horizontal axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wander {
    /// Its stationary sigma, m; 0: none.
    pub sigma_m: f64,
    pub time_constant_s: f64,
}

impl Wander {
    /// No wander: a position whose error the samples and the UAV share.
    pub const NONE: Self = Self {
        sigma_m: 0.0,
        time_constant_s: 1.0,
    };

    fn covariance_m2(&self, dt_s: f64) -> f64 {
        self.sigma_m * self.sigma_m * (-dt_s.abs() / self.time_constant_s).exp()
    }

    /// Per horizontal axis, of the difference between a least-squares line through samples of
    /// the wander at `ts` (s), evaluated at `at_s`, and the wander at `now_s`: what the line
    /// puts into the target's position at `at_s` that the UAV's position at `now_s` does not
    /// share. 0 with fewer than 2 distinct times.
    pub fn line_sigma_m(&self, ts: &[f64], at_s: f64, now_s: f64) -> f64 {
        let n = ts.len() as f64;
        let mean_t = ts.iter().sum::<f64>() / n;
        let stt: f64 = ts.iter().map(|t| (t - mean_t).powi(2)).sum();
        if stt <= 0.0 {
            return 0.0;
        }
        // The line at `at_s` is the samples weighted by these (they sum to one).
        let weights: Vec<f64> = ts
            .iter()
            .map(|t| 1.0 / n + (t - mean_t) * (at_s - mean_t) / stt)
            .collect();
        self.sum_sigma(ts, &weights, Some(now_s))
    }

    /// Per horizontal axis, of the wander's samples at `ts` weighted by `weights`, less the
    /// wander at `now_s` if given (a fit's estimate is such a sum of its samples).
    pub fn sum_sigma(&self, ts: &[f64], weights: &[f64], now_s: Option<f64>) -> f64 {
        if self.sigma_m <= 0.0 || self.time_constant_s <= 0.0 {
            return 0.0;
        }
        let samples: f64 = weights
            .iter()
            .zip(ts)
            .map(|(wi, ti)| {
                wi * weights
                    .iter()
                    .zip(ts)
                    .map(|(wj, tj)| wj * self.covariance_m2(ti - tj))
                    .sum::<f64>()
            })
            .sum();
        let now = now_s.map_or(0.0, |now| {
            self.covariance_m2(0.0)
                - 2.0
                    * weights
                        .iter()
                        .zip(ts)
                        .map(|(w, t)| w * self.covariance_m2(t - now))
                        .sum::<f64>()
        });
        (samples + now).max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    use super::*;

    const GNSS: Wander = Wander {
        sigma_m: 0.3,
        time_constant_s: 60.0,
    };

    /// 3 s of samples at 15 Hz, the newest at 0.
    fn window() -> Vec<f64> {
        (0..45).map(|k| (k as f64 - 44.0) / 15.0).collect()
    }

    #[test]
    fn a_bias_that_does_not_change_cancels_and_one_that_does_not_hold_does_not() {
        let ts = window();
        let still = Wander {
            sigma_m: 0.3,
            time_constant_s: 1e9,
        };
        assert!(still.line_sigma_m(&ts, 3.5, 0.0) < 1e-3);
        // A wander much faster than the window is white: the line averages it, and the UAV's
        // own (read after the newest sample) is the whole sigma, sqrt(0.3^2 (1 + the line's
        // own variance factor)).
        let white = Wander {
            sigma_m: 0.3,
            time_constant_s: 1e-6,
        };
        let n = ts.len() as f64;
        let mean = ts.iter().sum::<f64>() / n;
        let stt: f64 = ts.iter().map(|t| (t - mean).powi(2)).sum();
        let expected = 0.3 * (1.0 + 1.0 / n + (3.5 - mean).powi(2) / stt).sqrt();
        assert!((white.line_sigma_m(&ts, 3.5, 0.03) - expected).abs() < 1e-9);
        assert_eq!(GNSS.line_sigma_m(&[0.0], 3.5, 0.0), 0.0);
    }

    #[test]
    fn the_sigma_is_what_lines_through_drawn_wanders_miss_by() {
        // Independently: draw the Gauss-Markov wander at the sample times and now, fit the
        // line, and take the spread of its error 3.5 s on.
        let ts = window();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
        let dt = 1.0 / 15.0;
        let keep = (-dt / GNSS.time_constant_s).exp();
        let (runs, mut sum_sq) = (20_000, 0.0);
        for _ in 0..runs {
            let mut b = GNSS.sigma_m * z();
            let bs: Vec<f64> = ts
                .iter()
                .map(|_| {
                    b = b * keep + GNSS.sigma_m * (1.0 - keep * keep).sqrt() * z();
                    b
                })
                .collect();
            // The newest sample is now.
            let now = bs[bs.len() - 1];
            let n = ts.len() as f64;
            let (mt, mb) = (ts.iter().sum::<f64>() / n, bs.iter().sum::<f64>() / n);
            let stt: f64 = ts.iter().map(|t| (t - mt).powi(2)).sum();
            let slope: f64 = ts
                .iter()
                .zip(&bs)
                .map(|(t, b)| (t - mt) * (b - mb))
                .sum::<f64>()
                / stt;
            sum_sq += (mb + slope * (3.5 - mt) - now).powi(2);
        }
        let drawn = (sum_sq / runs as f64).sqrt();
        let computed = GNSS.line_sigma_m(&ts, 3.5, 0.0);
        assert!((drawn / computed - 1.0).abs() < 0.03, "{drawn} {computed}");
        // About the drift's 0.035 m/s over 3 s, carried the 5 s from the samples' mean.
        assert!((0.1..0.25).contains(&computed), "{computed}");
    }
}
