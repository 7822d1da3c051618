//! Paper eq 2 assumes the target keeps its velocity; the release needs that velocity far more
//! accurately than the position (it is multiplied by the ~2 s fall). The fused track's own
//! velocity comes from half a second of states (eq 13) and is noisy, so the planner fits a
//! straight line to the primary track's positions over a longer window: the slope is the
//! velocity, the residuals say how well it is known. A turn bends the track too little over
//! that window to see, so its rate comes from a longer one (`turn`); the line is then fitted
//! along that turn (a straight line's mean lies inside it) and carried along it to now. What
//! the residuals cannot show is given beside: how the rate's error moves the target now
//! (`Fit::turn_lever`) and what the UAV position's wander puts into the line
//! (`TargetFit::wander_sigma_m`).

use std::collections::VecDeque;

use nalgebra::{Matrix3, Matrix4, Vector2, Vector3, Vector4};
use trackdrop_ballistics::dispersion::Lever;
use trackdrop_ballistics::release::{arc, Target};
use trackdrop_messages::Track;

use crate::line::{Line, Window};
use crate::turn::{turn_rate, Noise, Sighting, TurnRate};
use crate::wander::Wander;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub position_cov_m2: Matrix3<f64>,
    pub velocity_cov_m2_s2: Matrix3<f64>,
    /// The acceleration of a parabola through the same samples beyond the turn's: what the
    /// prediction leaves out when the target weaves, speeds up or turns other than it did
    /// (zero, give or take the noise, when it does not).
    pub acceleration_ned_m_s2: Vector3<f64>,
    pub turn: TurnRate,
    /// What the turn rate's error does to the position and velocity, per rad/s.
    pub turn_lever: Lever,
    /// Time the fitted samples span.
    pub span_s: f64,
    /// Since the track's first sample.
    pub age_s: f64,
}

impl Fit {
    /// The target as eq 2, with the turn, predicts it from now.
    pub fn target(&self) -> Target {
        Target {
            position_ned_m: self.position_ned_m,
            velocity_ned_m_s: self.velocity_ned_m_s,
            turn_rate_rad_s: self.turn.rate_rad_s,
        }
    }
}

pub struct TargetFit {
    /// Filtered positions are correlated from sample to sample, so the textbook variance of a
    /// fit to them is too small; `noise.inflation` scales it up.
    noise: Noise,
    /// The slow error the samples share with the UAV's position, which no residual shows.
    wander: Wander,
    track_id: Option<u32>,
    /// The track's first sample's stamp.
    first_ns: u64,
    window: Window,
    /// The turn rate's samples; none kept without a turn window (no turn modelled).
    turn_window: Option<Window<Sighting>>,
    /// The turn those samples give, fitted as each comes (the planner asks more often).
    turn: TurnRate,
}

impl TargetFit {
    /// The line over `window_s`, the turn over `turn_window_s` (0: no turn modelled).
    pub fn new(window_s: f64, turn_window_s: f64, noise: Noise, wander: Wander) -> Self {
        Self {
            noise,
            wander,
            track_id: None,
            first_ns: 0,
            window: Window::new(window_s),
            turn_window: (turn_window_s > 0.0).then(|| Window::new(turn_window_s)),
            turn: TurnRate::NONE,
        }
    }

    /// A track sample, with the UAV's horizontal offset to it over its height above the
    /// ground when it was seen (see `Sighting`).
    pub fn push(&mut self, track: &Track, sight_per_height: Vector2<f64>) {
        if self.track_id != Some(track.id) {
            self.window.clear();
            self.turn_window.iter_mut().for_each(Window::clear);
            self.track_id = Some(track.id);
            self.first_ns = track.last_update_ns;
        }
        let position = track.position_ned_m.into();
        self.window.push(track.last_update_ns, position);
        if let Some(w) = &mut self.turn_window {
            let sighting = Sighting {
                position_ned_m: position,
                sight_per_height,
            };
            // The same sample again (the planner sees each track many times) changes nothing.
            if w.push(track.last_update_ns, sighting) {
                self.turn = turn_rate(w.samples(), self.noise);
            }
        }
    }

    /// The target's line through the samples, along the turn, evaluated at `now_ns`; `None`
    /// with fewer than 5 samples.
    pub fn at(&self, now_ns: u64) -> Option<Fit> {
        let samples = self.window.samples();
        let n = samples.len();
        if n < 5 {
            return None;
        }
        let line = Line::through(samples.iter())?;
        let turn = self.turn;
        let at_mean = along_turn(samples, &line, turn.rate_rad_s)?;
        let residual = samples
            .iter()
            .zip(&line.ts)
            .map(|((_, p), t)| {
                let r = p - at_mean.at(t - line.mean_t);
                r * r.transpose()
            })
            .sum::<Matrix3<f64>>()
            / (n - 2) as f64
            * self.noise.inflation;
        let dt_now = line.since_mean_s(now_ns);
        let velocity = at_mean.velocity_ned_m_s;
        let centripetal = turn.rate_rad_s * Vector3::new(-velocity.y, velocity.x, 0.0);
        Some(Fit {
            position_ned_m: at_mean.at(dt_now),
            velocity_ned_m_s: at_mean.velocity_at(dt_now),
            position_cov_m2: residual * (1.0 / n as f64 + dt_now * dt_now / line.stt),
            velocity_cov_m2_s2: residual / line.stt,
            acceleration_ned_m_s2: self.acceleration(&line.ts, line.mean_t, centripetal),
            turn,
            turn_lever: self.turn_lever(&line, dt_now),
            span_s: line.ts[n - 1] - line.ts[0],
            age_s: now_ns.saturating_sub(self.first_ns) as f64 * 1e-9,
        })
    }

    /// Per horizontal axis, of the target's position `ahead_s` after `now_ns` as the line
    /// puts it, from the wander of the position it was located from (see `wander`).
    pub fn wander_sigma_m(&self, now_ns: u64, ahead_s: f64) -> f64 {
        let Some(&(t0, _)) = self.window.samples().front() else {
            return 0.0;
        };
        let since = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
        let ts: Vec<f64> = self
            .window
            .samples()
            .iter()
            .map(|(t, _)| since(*t))
            .collect();
        let now_s = since(now_ns);
        self.wander.line_sigma_m(&ts, now_s + ahead_s, now_s)
    }

    /// How the target now moves with the turn rate (by central differences), each rate's
    /// line fitted anew: the error of the rate moves it from where the samples put it as
    /// much as it bends where it goes from there.
    fn turn_lever(&self, line: &Line, dt_now: f64) -> Lever {
        let h = 1e-3;
        let now = |rate: f64| {
            along_turn(self.window.samples(), line, self.turn.rate_rad_s + rate)
                .map(|t| (t.at(dt_now), t.velocity_at(dt_now)))
        };
        match (now(h), now(-h)) {
            (Some((p_plus, v_plus)), Some((p_minus, v_minus))) => Lever {
                position_ned_m: (p_plus - p_minus) / (2.0 * h),
                velocity_ned_m_s: (v_plus - v_minus) / (2.0 * h),
            },
            _ => Lever::default(),
        }
    }

    /// Least squares of `p(t) = p0 + v t + a t^2 / 2` over the samples (`ts` from the first,
    /// centred on `mean_t`): its `a` beyond `modelled`, each axis debiased by the estimate's
    /// own variance (its residuals', inflated as the line's are), so that on a track the
    /// model follows it is zero but for the rare draw; zero if the times cannot tell a
    /// parabola.
    fn acceleration(&self, ts: &[f64], mean_t: f64, modelled: Vector3<f64>) -> Vector3<f64> {
        let rows: Vec<Vector3<f64>> = ts
            .iter()
            .map(|t| {
                let tau = t - mean_t;
                Vector3::new(1.0, tau, 0.5 * tau * tau)
            })
            .collect();
        let normal: Matrix3<f64> = rows.iter().map(|r| r * r.transpose()).sum();
        let n = rows.len();
        let Some(inverse) = normal.try_inverse().filter(|_| n > 3) else {
            return Vector3::zeros();
        };
        let moments: Matrix3<f64> = rows
            .iter()
            .zip(self.window.samples())
            .map(|(r, (_, p))| r * p.transpose())
            .sum();
        let coefficients = inverse * moments;
        let residual_var = rows
            .iter()
            .zip(self.window.samples())
            .map(|(r, (_, p))| (p - coefficients.transpose() * r).map(|e| e * e))
            .sum::<Vector3<f64>>()
            / (n - 3) as f64
            * self.noise.inflation;
        // The wander bends the track too, smoothly, which the residuals do not show.
        let weights: Vec<f64> = rows.iter().map(|r| (inverse * r)[2]).collect();
        let wander = self.wander.sum_sigma(ts, &weights, None).powi(2);
        let variance = residual_var * inverse[(2, 2)] + Vector3::new(wander, wander, 0.0);
        let a = coefficients.row(2).transpose() - modelled;
        a.zip_map(&variance, |a, var| {
            a.signum() * (a * a - var).max(0.0).sqrt()
        })
    }
}

/// The target at the samples' mean time, turning at `rate`: the least-squares coordinated
/// turn through the samples at that rate, its horizontal position and velocity there (the
/// line's, but for the turn: a line's mean lies inside the turn, by `a var(t) / 2` for its
/// centripetal `a`, 0.17 m for the envelope's 3 m/s turn over 3 s), and the line's height
/// and climb. `None` if the times cannot tell a velocity.
fn along_turn(samples: &VecDeque<(u64, Vector3<f64>)>, line: &Line, rate: f64) -> Option<Target> {
    // p(t) = c + along(t) v + right(t) (d x v), d x v = (-v_e, v_n), t from the mean time:
    // per sample two rows of (c_n, c_e, v_n, v_e).
    let mut normal = Matrix4::zeros();
    let mut moments = Vector4::zeros();
    for ((_, p), t) in samples.iter().zip(&line.ts) {
        let (along, right) = arc(rate, t - line.mean_t);
        let north = Vector4::new(1.0, 0.0, along, -right);
        let east = Vector4::new(0.0, 1.0, right, along);
        normal += north * north.transpose() + east * east.transpose();
        moments += north * p.x + east * p.y;
    }
    let x = normal.cholesky()?.solve(&moments);
    Some(Target {
        position_ned_m: Vector3::new(x[0], x[1], line.mean.z),
        velocity_ned_m_s: Vector3::new(x[2], x[3], line.slope.z),
        turn_rate_rad_s: rate,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The line fit's noise as the tests take it: uninflated, the height known.
    const EXACT: Noise = Noise {
        inflation: 1.0,
        height_sigma_m: 0.0,
    };

    fn track(id: u32, t: f64, x: f64) -> Track {
        Track {
            id,
            position_ned_m: [x, 1.0, 0.0],
            last_update_ns: (t * 1e9) as u64,
            ..Default::default()
        }
    }

    #[test]
    fn a_noisy_straight_line_gives_its_slope_and_an_honest_spread() {
        let mut fit = TargetFit::new(3.0, 0.0, EXACT, Wander::NONE);
        // 2 m/s with a +-0.1 m zigzag at 15 Hz over 3 s.
        for k in 0..45 {
            let t = k as f64 / 15.0;
            fit.push(
                &track(1, t, 2.0 * t + if k % 2 == 0 { 0.1 } else { -0.1 }),
                Vector2::zeros(),
            );
        }
        let f = fit.at((2.9333 * 1e9) as u64).unwrap();
        assert!(
            (f.velocity_ned_m_s.x - 2.0).abs() < 0.02,
            "{}",
            f.velocity_ned_m_s
        );
        assert!((f.position_ned_m.x - 2.0 * 2.9333).abs() < 0.05);
        // Residual sigma 0.1 m; slope sigma = 0.1 / sqrt(sum (t - mean)^2) ~ 0.026 m/s.
        let sigma_v = f.velocity_cov_m2_s2[(0, 0)].sqrt();
        assert!((0.015..0.04).contains(&sigma_v), "{sigma_v}");
        assert!((f.span_s - 44.0 / 15.0).abs() < 1e-9);
    }

    #[test]
    fn a_parabola_gives_its_acceleration_and_a_line_none() {
        let (mut curving, mut straight) = (
            TargetFit::new(3.0, 0.0, EXACT, Wander::NONE),
            TargetFit::new(3.0, 0.0, EXACT, Wander::NONE),
        );
        for k in 0..45 {
            let t = k as f64 / 15.0;
            // x = 1 + 2 t + 0.4 t^2 / 2: 0.4 m/s^2 along north.
            curving.push(&track(1, t, 1.0 + 2.0 * t + 0.2 * t * t), Vector2::zeros());
            straight.push(&track(1, t, 2.0 * t), Vector2::zeros());
        }
        let a = curving.at(3_000_000_000).unwrap().acceleration_ned_m_s2;
        assert!((a - Vector3::new(0.4, 0.0, 0.0)).norm() < 1e-9, "{a}");
        let a = straight.at(3_000_000_000).unwrap().acceleration_ned_m_s2;
        assert!(a.norm() < 1e-9, "{a}");
    }

    #[test]
    fn a_bend_the_positions_wander_could_make_is_no_acceleration() {
        // A GNSS bias wandering 0.3 m over 60 s bends 3 s of track by ~0.04 m/s^2 (1 sigma):
        // a noiseless bend of 0.02 m/s^2 is an acceleration to a fit that knows no wander, and
        // none to one that does.
        let gnss = Wander {
            sigma_m: 0.3,
            time_constant_s: 60.0,
        };
        let (mut unaware, mut aware) = (
            TargetFit::new(3.0, 0.0, EXACT, Wander::NONE),
            TargetFit::new(3.0, 0.0, EXACT, gnss),
        );
        for k in 0..45 {
            let t = k as f64 / 15.0;
            let bent = track(1, t, 2.0 * t + 0.01 * t * t);
            unaware.push(&bent, Vector2::zeros());
            aware.push(&bent, Vector2::zeros());
        }
        let now = (44.0 / 15.0 * 1e9) as u64;
        let a = unaware.at(now).unwrap().acceleration_ned_m_s2;
        assert!((a.x - 0.02).abs() < 1e-6, "{a}");
        assert_eq!(
            aware.at(now).unwrap().acceleration_ned_m_s2,
            Vector3::zeros()
        );
    }

    #[test]
    fn a_slow_turn_is_predicted_along_its_circle_where_the_line_runs_off_it() {
        // The envelope's slow turn (1 m/s on a 20 m circle, turning left from east) at 15 Hz
        // for 12 s, with a +-0.1 m zigzag; then where it will be 3.5 s on, as the release
        // needs it (1.5 s of line lag, a 2 s fall).
        let circle = |t: f64| {
            let a = t / 20.0;
            Vector3::new(20.0 * (1.0 - a.cos()), 20.0 * a.sin(), 0.0)
        };
        let (mut turning, mut straight) = (
            TargetFit::new(3.0, 10.0, EXACT, Wander::NONE),
            TargetFit::new(3.0, 0.0, EXACT, Wander::NONE),
        );
        for k in 0..180 {
            let t = k as f64 / 15.0;
            let wiggle = if k % 2 == 0 { 0.1 } else { -0.1 };
            let p = circle(t) + Vector3::new(wiggle, wiggle, 0.0);
            let track = Track {
                id: 1,
                position_ned_m: p.into(),
                last_update_ns: (t * 1e9) as u64,
                ..Default::default()
            };
            turning.push(&track, Vector2::zeros());
            straight.push(&track, Vector2::zeros());
        }
        let now = 179.0 / 15.0;
        let ahead = circle(now + 3.5);
        let turning = turning.at((now * 1e9) as u64).unwrap();
        assert!(
            (turning.turn.rate_rad_s + 0.05).abs() < 0.003,
            "{:?}",
            turning.turn
        );
        let miss = (turning.target().at(3.5) - ahead).norm();
        assert!(miss < 0.05, "{miss}");
        // The straight line: 1 m/s x 0.05 rad/s x (1.5 + 3.5 s)^2 / 2, less the lever arm's
        // variance, off the circle; and no turn drawn.
        let straight = straight.at((now * 1e9) as u64).unwrap();
        assert_eq!(straight.turn, TurnRate::NONE);
        let miss = (straight.target().at(3.5) - ahead).norm();
        assert!((0.45..0.7).contains(&miss), "{miss}");
    }

    #[test]
    fn a_fast_turn_is_fitted_on_its_circle_not_inside_it() {
        // The envelope's 3 m/s turn on its 20 m circle, noiseless at 15 Hz: the 3 s line's
        // mean lies `w v var(t) / 2` = 0.17 m inside the circle, where the fit must not put
        // the target now nor 3.5 s on.
        let (radius, rate) = (20.0, 3.0 / 20.0);
        let circle = |t: f64| {
            let a = rate * t;
            Vector3::new(radius * a.sin(), radius * (1.0 - a.cos()), 0.0)
        };
        let mut fit = TargetFit::new(3.0, 10.0, EXACT, Wander::NONE);
        for k in 0..180 {
            let t = k as f64 / 15.0;
            let track = Track {
                id: 1,
                position_ned_m: circle(t).into(),
                last_update_ns: (t * 1e9) as u64,
                ..Default::default()
            };
            fit.push(&track, Vector2::zeros());
        }
        let now = 179.0 / 15.0;
        let f = fit.at((now * 1e9) as u64).unwrap();
        assert!((f.turn.rate_rad_s - rate).abs() < 1e-4, "{:?}", f.turn);
        for ahead in [0.0, 3.5] {
            let miss = (f.target().at(ahead) - circle(now + ahead)).norm();
            assert!(miss < 0.02, "{ahead} s on: {miss}");
        }
    }

    #[test]
    fn a_new_track_starts_a_new_fit_and_few_samples_give_none() {
        let mut fit = TargetFit::new(3.0, 0.0, EXACT, Wander::NONE);
        for k in 0..10 {
            fit.push(&track(1, k as f64 * 0.1, 0.0), Vector2::zeros());
        }
        assert!(fit.at(1_000_000_000).is_some());
        fit.push(&track(2, 1.1, 5.0), Vector2::zeros());
        assert!(fit.at(1_100_000_000).is_none());
    }
}
