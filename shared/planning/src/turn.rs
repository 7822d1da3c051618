//! The target's turn rate, from a longer stretch of its track than the line fit's: a car
//! turning a 20 m circle at 1 m/s bends 6 cm from its chord over the line's 3 s, below the
//! track's noise, but 2.5 m over 10 s. The least-squares coordinated turn (constant speed and
//! turn rate) through the samples, by variable projection: for a given turn rate the model is
//! linear in the position and velocity, so the fit is a search over the turn rate alone, from
//! where a parabola through the same samples puts it.
//!
//! Over 10 s of an approach the view changes, and with it the track's error: a height known
//! `dh` too high puts each ground point `dh / h` of its distance further off along the line of
//! sight, which bends the track as much as the slow turn does (docs/results.md, "The turn in
//! eq 2"). So the fit takes that height error as a sixth unknown, linear as the position and
//! velocity are, held to its known size (the planner's `height_sigma_m`) by a prior.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Matrix3x2, SMatrix, SVector, Vector2, Vector3};
use trackdrop_ballistics::release::arc;

/// No turn faster than this is looked for (5 m/s on a 10 m circle), nor said to be less known.
pub const MAX_TURN_RATE_RAD_S: f64 = 0.5;

/// Slower than this, a target's heading is its track's wander: no turn is fitted. (A stopped
/// target's track drifts at 0.05-0.1 m/s, and the rate its curvature gives is that drift's,
/// which the approach would fly at the vehicle's speed.)
pub const MIN_TURN_SPEED_M_S: f64 = 0.5;

/// A fitted rate within this many of its sigmas of none is taken as none, its sigma still
/// drawn: on a straight track the rate is the track's noise, and a vehicle flown at an aim
/// point it bends, with a prediction it bends, lands worse than one flown straight (drop-20m,
/// 200 runs: CEP50 0.208 m with every rate taken, 0.168 m with this; the slow turn's rates
/// are 20 sigmas and more).
pub const SIGNIFICANT_SIGMAS: f64 = 3.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnRate {
    /// Positive turns north toward east (to the right), as `Target::turn_rate_rad_s`; the
    /// fitted rate debiased by its own variance, and none unless it is significant.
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

    /// The sigma a prediction draws the rate with: a rate taken bends with the track's slow
    /// errors, which the fit's residuals do not show, so its variance is scaled by
    /// `inflation`; a rate within `SIGNIFICANT_SIGMAS` of none, taken as none, keeps the
    /// fit's own sigma of none.
    pub fn drawn_sigma_rad_s(&self, inflation: f64) -> f64 {
        if self.rate_rad_s == 0.0 {
            self.sigma_rad_s
        } else {
            self.sigma_rad_s * inflation.sqrt()
        }
    }
}

/// A sample of the track as the turn is fitted to it: where the target was seen, and from
/// where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    pub position_ned_m: Vector3<f64>,
    /// The horizontal offset of the target from the UAV over the UAV's height above the
    /// ground: how far (m) a metre of height error moves this ground point.
    pub sight_per_height: Vector2<f64>,
}

/// What the fit knows of the samples' errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// The samples are correlated (filtered positions), so their residual variance is
    /// scaled up by this, as the line fit's is.
    pub inflation: f64,
    /// Of the height the samples were located from, over the whole window (a barometer's
    /// bias); 0 fits none.
    pub height_sigma_m: f64,
}

/// The coordinated turn through stamped sightings (ns, NED m); `NONE` when the samples
/// cannot tell one.
pub fn turn_rate(samples: &VecDeque<(u64, Sighting)>, noise: Noise) -> TurnRate {
    let Some((fit, mut rate)) = Samples::of(samples, noise) else {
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
    // Two coordinates a sample and the prior's one, six parameters.
    let n = fit.ts.len() as f64;
    let residual_var = fit.sse(rate) / (2.0 * n - 5.0) * noise.inflation;
    // Near its minimum the residual is sse_min + (w - rate)^2 curvature / 2, so the rate's
    // variance is the residual variance over half the curvature.
    let variance = 2.0 * residual_var / curvature;
    let sigma = variance.sqrt().min(MAX_TURN_RATE_RAD_S);
    TurnRate {
        rate_rad_s: if rate.abs() > SIGNIFICANT_SIGMAS * sigma {
            rate.signum() * (rate * rate - variance).max(0.0).sqrt()
        } else {
            0.0
        },
        sigma_rad_s: sigma,
    }
}

/// The samples, their times from the newest (s, negative).
struct Samples {
    ts: Vec<f64>,
    ps: Vec<Vector2<f64>>,
    /// Each sight per height times the height's sigma: the error's regressor, its unknown
    /// then the height error in sigmas.
    sights: Vec<Vector2<f64>>,
    /// The weight of that unknown's prior (zero mean, one sigma) against the samples' squares.
    prior: f64,
}

impl Samples {
    /// The samples, and the turn rate the search starts from; `None` with too few of them, or
    /// where a parabola cannot tell a turn (see `parabola`).
    fn of(samples: &VecDeque<(u64, Sighting)>, noise: Noise) -> Option<(Self, f64)> {
        let &(newest, _) = samples.back()?;
        if samples.len() < 6 {
            return None;
        }
        let ts: Vec<f64> = samples
            .iter()
            .map(|(t, _)| -((newest - t) as f64 * 1e-9))
            .collect();
        let ps: Vec<_> = samples.iter().map(|(_, s)| s.position_ned_m.xy()).collect();
        let (rate, parabola_var) = parabola(&ts, &ps)?;
        let sights = samples
            .iter()
            .map(|(_, s)| s.sight_per_height * noise.height_sigma_m)
            .collect();
        // The prior holds the height error to its sigma against the samples' noise, which the
        // parabola tells (a turn of up to a radian over the window bends from it by
        // centimetres).
        let prior = parabola_var * noise.inflation;
        Some((
            Self {
                ts,
                ps,
                sights,
                prior,
            },
            rate,
        ))
    }

    /// The least squares of the best turn at `rate` through the samples, the prior's term
    /// with them: the position and velocity at the newest sample and the height error,
    /// least squares for that rate.
    fn sse(&self, rate: f64) -> f64 {
        // p(t) = c + along(t) v + right(t) (d x v) + b s(t), d x v = (-v_e, v_n): per sample
        // two rows of the parameters (c_n, c_e, v_n, v_e, b).
        let rows = |t: f64, s: &Vector2<f64>| {
            let (along, right) = arc(rate, t);
            (
                SVector::<f64, 5>::new(1.0, 0.0, along, -right, s.x),
                SVector::<f64, 5>::new(0.0, 1.0, right, along, s.y),
            )
        };
        let mut normal = SMatrix::<f64, 5, 5>::zeros();
        normal[(4, 4)] = self.prior;
        let mut moments = SVector::<f64, 5>::zeros();
        for ((&t, p), s) in self.ts.iter().zip(&self.ps).zip(&self.sights) {
            let (north, east) = rows(t, s);
            normal += north * north.transpose() + east * east.transpose();
            moments += north * p.x + east * p.y;
        }
        let Some(parameters) = normal.cholesky().map(|c| c.solve(&moments)) else {
            return f64::INFINITY;
        };
        let data: f64 = self
            .ts
            .iter()
            .zip(&self.ps)
            .zip(&self.sights)
            .map(|((&t, p), s)| {
                let (north, east) = rows(t, s);
                (p.x - north.dot(&parameters)).powi(2) + (p.y - east.dot(&parameters)).powi(2)
            })
            .sum();
        data + self.prior * parameters[4].powi(2)
    }
}

/// The rate a parabola's acceleration across its velocity gives, at the newest sample (where
/// the search starts), and the variance of the parabola's residual per coordinate. `None` if
/// the times cannot tell a parabola or the target moves slower than `MIN_TURN_SPEED_M_S`.
fn parabola(ts: &[f64], ps: &[Vector2<f64>]) -> Option<(f64, f64)> {
    let rows = ts.iter().map(|&t| Vector3::new(1.0, t, 0.5 * t * t));
    let normal: Matrix3<f64> = rows.clone().map(|r| r * r.transpose()).sum();
    let inverse = normal.try_inverse()?;
    let moments: Matrix3x2<f64> = rows.clone().zip(ps).map(|(r, p)| r * p.transpose()).sum();
    let c = inverse * moments;
    let (v, a) = (c.row(1).transpose(), c.row(2).transpose());
    let speed2 = v.norm_squared();
    if speed2 <= MIN_TURN_SPEED_M_S.powi(2) {
        return None;
    }
    let sse: f64 = rows
        .zip(ps)
        .map(|(r, p)| (p - c.transpose() * r).norm_squared())
        .sum();
    let rate = ((v.x * a.y - v.y * a.x) / speed2).clamp(-MAX_TURN_RATE_RAD_S, MAX_TURN_RATE_RAD_S);
    Some((rate, sse / (2.0 * ts.len() as f64 - 6.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const KNOWN_HEIGHT: Noise = Noise {
        inflation: 1.0,
        height_sigma_m: 0.0,
    };

    /// 10 s at 15 Hz of a target starting north at `speed` and turning at `rate`, each
    /// position off by a zigzag of `noise` m along both axes.
    fn track(speed: f64, rate: f64, noise: f64) -> VecDeque<(u64, Sighting)> {
        seen(speed, rate, noise, |_, _| Vector2::zeros(), 0.0)
    }

    /// The same, seen from `uav(t, target)` at 20 m with the height `height_error_m` off.
    fn seen(
        speed: f64,
        rate: f64,
        noise: f64,
        uav: impl Fn(f64, Vector2<f64>) -> Vector2<f64>,
        height_error_m: f64,
    ) -> VecDeque<(u64, Sighting)> {
        (0..150)
            .map(|k| {
                let t = k as f64 / 15.0;
                let (along, right) = arc(rate, t);
                let truth = Vector2::new(speed * along, speed * right);
                let wiggle = if k % 2 == 0 { noise } else { -noise };
                let from_uav = truth - uav(t, truth);
                let p = truth + from_uav * height_error_m / 20.0 + Vector2::new(wiggle, -wiggle);
                let sighting = Sighting {
                    position_ned_m: Vector3::new(p.x, p.y, 0.0),
                    sight_per_height: (p - uav(t, truth)) / (20.0 + height_error_m),
                };
                ((t * 1e9) as u64 + 1_000_000_000, sighting)
            })
            .collect()
    }

    #[test]
    fn a_slow_turn_the_line_cannot_see_is_found_over_ten_seconds() {
        // The envelope's slow turn: 1 m/s on a 20 m circle, with 0.2 m of noise.
        let right = turn_rate(&track(1.0, 0.05, 0.2), KNOWN_HEIGHT);
        assert!((right.rate_rad_s - 0.05).abs() < 0.005, "{right:?}");
        assert!((0.0005..0.005).contains(&right.sigma_rad_s), "{right:?}");
        let left = turn_rate(&track(1.0, -0.05, 0.2), KNOWN_HEIGHT);
        assert!((left.rate_rad_s + 0.05).abs() < 0.005, "{left:?}");
    }

    #[test]
    fn a_fast_turn_is_fitted_to_its_rate_past_where_a_parabola_holds() {
        // 5 m/s on a 20 m circle: 2.5 rad over the window, no noise.
        let fast = turn_rate(&track(5.0, 0.25, 0.0), KNOWN_HEIGHT);
        assert!((fast.rate_rad_s - 0.25).abs() < 1e-6, "{fast:?}");
        assert!(fast.sigma_rad_s < 1e-6, "{fast:?}");
    }

    #[test]
    fn a_straight_track_turns_not_at_all_and_a_stopped_one_says_nothing() {
        let straight = turn_rate(&track(1.0, 0.0, 0.2), KNOWN_HEIGHT);
        assert!(straight.rate_rad_s.abs() < 0.002, "{straight:?}");
        assert!(straight.sigma_rad_s < 0.005, "{straight:?}");
        assert_eq!(
            turn_rate(&track(0.0, 0.0, 0.2), KNOWN_HEIGHT),
            TurnRate::NONE
        );
        // A stopped target's track drifting at 0.1 m/s on a curve: its drift, not a turn.
        assert_eq!(
            turn_rate(&track(0.1, 0.3, 0.0), KNOWN_HEIGHT),
            TurnRate::NONE
        );
        let few: VecDeque<_> = track(1.0, 0.05, 0.0).into_iter().take(5).collect();
        assert_eq!(turn_rate(&few, KNOWN_HEIGHT), TurnRate::NONE);
    }

    #[test]
    fn a_height_error_seen_through_a_changing_view_is_fitted_not_taken_for_a_turn() {
        // The UAV swings in from 30 m behind and 20 m to the side of a target driving north
        // at 1 m/s to 8 m behind it, slowing as it closes, with its height 0.5 m off.
        let uav = |t: f64, target: Vector2<f64>| {
            let closed = 1.0 - (-t / 4.0).exp();
            target - Vector2::new(30.0 - 22.0 * closed, 20.0 * (1.0 - closed))
        };
        let noise = Noise {
            inflation: 1.0,
            height_sigma_m: 0.5,
        };
        for (rate, error) in [(0.0, 0.5), (0.0, -0.5), (-0.05, 0.5), (0.05, -0.5)] {
            let samples = seen(1.0, rate, 0.05, uav, error);
            // Taken as known, the height's error bends the track into a turn that is not there.
            let blind = turn_rate(&samples, KNOWN_HEIGHT);
            assert!(
                (blind.rate_rad_s - rate).abs() > 0.007,
                "{rate} {error} {blind:?}"
            );
            let fitted = turn_rate(&samples, noise);
            assert!(
                (fitted.rate_rad_s - rate).abs() < 0.005,
                "{rate} {error} {fitted:?}"
            );
            // And the rate said to be less well known with the height not known at all.
            assert!(
                fitted.sigma_rad_s > blind.sigma_rad_s,
                "{fitted:?} {blind:?}"
            );
        }
    }
}
