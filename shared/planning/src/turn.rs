//! The target's turn rate, from a longer stretch of its track than the line fit's: a car
//! turning a 20 m circle at 1 m/s bends 6 cm from its chord over the line's 3 s, below the
//! track's noise, but 2.5 m over 10 s. The least-squares coordinated turn (constant speed and
//! turn rate) through the samples, by variable projection: for a given turn rate the model is
//! linear in the position and velocity, so the fit is a search over the turn rate alone, from
//! where a parabola through the same samples puts it.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Matrix3x2, Matrix4, Vector2, Vector3, Vector4};
use trackdrop_ballistics::release::arc;

/// No turn faster than this is looked for (5 m/s on a 10 m circle), nor said to be less known.
pub const MAX_TURN_RATE_RAD_S: f64 = 0.5;

/// Slower than this, a target's heading is its track's wander: no turn is fitted. (A stopped
/// target's track drifts at 0.05-0.1 m/s, and the rate its curvature gives is that drift's,
/// which the approach would fly at the vehicle's speed.)
pub const MIN_TURN_SPEED_M_S: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnRate {
    /// Positive turns north toward east (to the right), as `Target::turn_rate_rad_s`; the
    /// fitted rate debiased by its own variance, so that a straight track gives none but for
    /// the rare draw.
    pub rate_rad_s: f64,
    pub sigma_rad_s: f64,
}

impl TurnRate {
    /// No turn, and none drawn: what the samples say when they cannot tell one (too few, or
    /// a target that hardly moves, whose velocity's own error is drawn already), and the
    /// model without turns.
    pub const NONE: Self = Self {
        rate_rad_s: 0.0,
        sigma_rad_s: 0.0,
    };
}

/// The coordinated turn through stamped horizontal positions (ns, NED m), their residual
/// variance scaled by `inflation` (the samples are correlated, as the line fit's are);
/// `NONE` when the samples cannot tell one.
pub fn turn_rate(samples: &VecDeque<(u64, Vector3<f64>)>, inflation: f64) -> TurnRate {
    let Some(fit) = Samples::of(samples) else {
        return TurnRate::NONE;
    };
    let Some(mut rate) = fit.parabola_turn_rate() else {
        return TurnRate::NONE;
    };
    // Newton on the profile of the residual, its derivatives by central differences.
    let h = 1e-3;
    let mut curvature = 0.0;
    for _ in 0..4 {
        let (minus, here, plus) = (fit.sse(rate - h), fit.sse(rate), fit.sse(rate + h));
        curvature = (plus - 2.0 * here + minus) / (h * h);
        if curvature <= 0.0 {
            return TurnRate::NONE;
        }
        let step = (plus - minus) / (2.0 * h) / curvature;
        rate = (rate - step).clamp(-MAX_TURN_RATE_RAD_S, MAX_TURN_RATE_RAD_S);
        if step.abs() < 1e-6 {
            break;
        }
    }
    // Two coordinates a sample, five parameters.
    let n = fit.ts.len() as f64;
    let residual_var = fit.sse(rate) / (2.0 * n - 5.0) * inflation;
    // Near its minimum the residual is sse_min + (w - rate)^2 curvature / 2, so the rate's
    // variance is the residual variance over half the curvature.
    let variance = 2.0 * residual_var / curvature;
    let sigma = variance.sqrt().min(MAX_TURN_RATE_RAD_S);
    TurnRate {
        rate_rad_s: rate.signum() * (rate * rate - variance).max(0.0).sqrt(),
        sigma_rad_s: sigma,
    }
}

/// The samples, their times from the newest (s, negative).
struct Samples {
    ts: Vec<f64>,
    ps: Vec<Vector2<f64>>,
}

impl Samples {
    fn of(samples: &VecDeque<(u64, Vector3<f64>)>) -> Option<Self> {
        let &(newest, _) = samples.back()?;
        if samples.len() < 6 {
            return None;
        }
        let ts = samples
            .iter()
            .map(|(t, _)| -((newest - t) as f64 * 1e-9))
            .collect();
        let ps = samples.iter().map(|(_, p)| p.xy()).collect();
        Some(Self { ts, ps })
    }

    /// The rate a parabola's acceleration across its velocity gives, at the newest sample:
    /// where the search starts. `None` if the times cannot tell a parabola or the target
    /// moves slower than `MIN_TURN_SPEED_M_S`.
    fn parabola_turn_rate(&self) -> Option<f64> {
        let rows = self.ts.iter().map(|&t| Vector3::new(1.0, t, 0.5 * t * t));
        let normal: Matrix3<f64> = rows.clone().map(|r| r * r.transpose()).sum();
        let inverse = normal.try_inverse()?;
        let moments: Matrix3x2<f64> = rows.zip(&self.ps).map(|(r, p)| r * p.transpose()).sum();
        let c = inverse * moments;
        let (v, a) = (c.row(1).transpose(), c.row(2).transpose());
        let speed2 = v.norm_squared();
        (speed2 > MIN_TURN_SPEED_M_S.powi(2)).then(|| {
            ((v.x * a.y - v.y * a.x) / speed2).clamp(-MAX_TURN_RATE_RAD_S, MAX_TURN_RATE_RAD_S)
        })
    }

    /// The sum of squared residuals of the best turn at `rate` through the samples: the
    /// position and velocity at the newest sample least squares for that rate.
    fn sse(&self, rate: f64) -> f64 {
        // p(t) = c + along(t) v + right(t) (d x v), d x v = (-v_e, v_n): per sample two rows
        // of the parameters (c_n, c_e, v_n, v_e).
        let rows = |t: f64| {
            let (along, right) = arc(rate, t);
            (
                Vector4::new(1.0, 0.0, along, -right),
                Vector4::new(0.0, 1.0, right, along),
            )
        };
        let mut normal = Matrix4::zeros();
        let mut moments = Vector4::zeros();
        for (&t, p) in self.ts.iter().zip(&self.ps) {
            let (north, east) = rows(t);
            normal += north * north.transpose() + east * east.transpose();
            moments += north * p.x + east * p.y;
        }
        let Some(parameters) = normal.cholesky().map(|c| c.solve(&moments)) else {
            return f64::INFINITY;
        };
        self.ts
            .iter()
            .zip(&self.ps)
            .map(|(&t, p)| {
                let (north, east) = rows(t);
                (p.x - north.dot(&parameters)).powi(2) + (p.y - east.dot(&parameters)).powi(2)
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 10 s at 15 Hz of a target starting north at `speed` and turning at `rate`, each
    /// position off by a zigzag of `noise` m along both axes.
    fn track(speed: f64, rate: f64, noise: f64) -> VecDeque<(u64, Vector3<f64>)> {
        (0..150)
            .map(|k| {
                let t = k as f64 / 15.0;
                let (along, right) = arc(rate, t);
                let wiggle = if k % 2 == 0 { noise } else { -noise };
                let p = Vector3::new(speed * along + wiggle, speed * right - wiggle, 0.0);
                ((t * 1e9) as u64 + 1_000_000_000, p)
            })
            .collect()
    }

    #[test]
    fn a_slow_turn_the_line_cannot_see_is_found_over_ten_seconds() {
        // The envelope's slow turn: 1 m/s on a 20 m circle, with 0.2 m of noise.
        let right = turn_rate(&track(1.0, 0.05, 0.2), 1.0);
        assert!((right.rate_rad_s - 0.05).abs() < 0.005, "{right:?}");
        assert!((0.0005..0.005).contains(&right.sigma_rad_s), "{right:?}");
        let left = turn_rate(&track(1.0, -0.05, 0.2), 1.0);
        assert!((left.rate_rad_s + 0.05).abs() < 0.005, "{left:?}");
    }

    #[test]
    fn a_fast_turn_is_fitted_to_its_rate_past_where_a_parabola_holds() {
        // 5 m/s on a 20 m circle: 2.5 rad over the window, no noise.
        let fast = turn_rate(&track(5.0, 0.25, 0.0), 1.0);
        assert!((fast.rate_rad_s - 0.25).abs() < 1e-6, "{fast:?}");
        assert!(fast.sigma_rad_s < 1e-6, "{fast:?}");
    }

    #[test]
    fn a_straight_track_turns_not_at_all_and_a_stopped_one_says_nothing() {
        let straight = turn_rate(&track(1.0, 0.0, 0.2), 1.0);
        assert!(straight.rate_rad_s.abs() < 0.002, "{straight:?}");
        assert!(straight.sigma_rad_s < 0.005, "{straight:?}");
        assert_eq!(turn_rate(&track(0.0, 0.0, 0.2), 1.0), TurnRate::NONE);
        // A stopped target's track drifting at 0.1 m/s on a curve: its drift, not a turn.
        assert_eq!(turn_rate(&track(0.1, 0.3, 0.0), 1.0), TurnRate::NONE);
        let few: VecDeque<_> = track(1.0, 0.05, 0.0).into_iter().take(5).collect();
        assert_eq!(turn_rate(&few, 1.0), TurnRate::NONE);
    }
}
