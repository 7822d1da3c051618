//! Paper eq 1 solved: with linear drag the velocity relaxes exponentially toward the terminal
//! velocity `v_inf = w + (g/k) e_z`:
//!
//! `v(t) = v_inf + (v0 - v_inf) e^{-kt}`,
//! `p(t) = p0 + v_inf t + (v0 - v_inf) (1 - e^{-kt}) / k`.
//!
//! As k -> 0 this becomes the vacuum parabola; the factors are evaluated by series there, so
//! small k loses no precision.

use nalgebra::Vector3;

use crate::{Drag, Environment, PayloadState};

/// `(1 - e^{-kt}) / k` and `e^{-kt}`, accurate for any k >= 0.
fn decay(k: f64, t: f64) -> (f64, f64) {
    let x = k * t;
    if x.abs() < 1e-4 {
        // 1 - x/2 + x^2/6 - x^3/24, times t: the error is below 1e-17 t.
        let lag = t * (1.0 - x / 2.0 + x * x / 6.0 - x * x * x / 24.0);
        (lag, (-x).exp())
    } else {
        ((-(-x).exp_m1()) / k, (-x).exp())
    }
}

/// The payload's state `t` seconds after `initial`, for no drag or linear drag; `None` for
/// quadratic drag, which has no closed form in 3D.
pub fn state_at(env: &Environment, initial: &PayloadState, t: f64) -> Option<PayloadState> {
    let g = Vector3::new(0.0, 0.0, env.gravity_m_s2);
    let (p0, v0) = (initial.position_ned_m, initial.velocity_ned_m_s);
    match env.drag {
        Drag::None => Some(PayloadState {
            position_ned_m: p0 + v0 * t + g * (0.5 * t * t),
            velocity_ned_m_s: v0 + g * t,
        }),
        Drag::Linear { k_per_s: k } => {
            let (lag, fade) = decay(k, t);
            // v_inf t + (v0 - v_inf) lag, written so that k -> 0 needs no division by k:
            // v_inf = w + g/k, and g/k (t - lag) -> g t^2 / 2.
            let w = env.wind_ned_m_s;
            let vacuum_like = if k * t < 1e-4 {
                t * t * (0.5 - k * t / 6.0 + (k * t).powi(2) / 24.0)
            } else {
                (t - lag) / k
            };
            let position = p0 + w * t + (v0 - w) * lag + g * vacuum_like;
            let velocity = w + (v0 - w) * fade + g * lag;
            Some(PayloadState {
                position_ned_m: position,
                velocity_ned_m_s: velocity,
            })
        }
        Drag::Quadratic { .. } => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start(v0: Vector3<f64>) -> PayloadState {
        PayloadState {
            position_ned_m: Vector3::new(0.0, 0.0, -20.0),
            velocity_ned_m_s: v0,
        }
    }

    #[test]
    fn without_drag_it_is_the_textbook_parabola() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        let s = state_at(&env, &start(Vector3::new(5.0, 0.0, 0.0)), 2.0).unwrap();
        assert!(
            (s.position_ned_m - Vector3::new(10.0, 0.0, -20.0 + 0.5 * env.gravity_m_s2 * 4.0))
                .norm()
                < 1e-12
        );
    }

    #[test]
    fn tiny_drag_converges_to_the_parabola() {
        let vacuum = Environment::new(Drag::None, Vector3::zeros());
        let tiny = Environment::new(Drag::Linear { k_per_s: 1e-12 }, Vector3::zeros());
        let s0 = start(Vector3::new(5.0, 1.0, -2.0));
        let (a, b) = (
            state_at(&vacuum, &s0, 3.0).unwrap(),
            state_at(&tiny, &s0, 3.0).unwrap(),
        );
        // The drag itself changes the state by about k t |v| ~ 1e-10 here.
        assert!((a.position_ned_m - b.position_ned_m).norm() < 1e-9);
        assert!((a.velocity_ned_m_s - b.velocity_ned_m_s).norm() < 1e-9);
    }

    #[test]
    fn the_series_and_the_exponential_agree_where_they_meet() {
        let k = 0.5;
        for t in [0.9999e-4 / k, 1.0001e-4 / k] {
            let (lag, _) = decay(k, t);
            let exact = (1.0 - (-k * t).exp()) / k;
            assert!((lag - exact).abs() < 1e-15, "{lag} vs {exact}");
        }
    }

    #[test]
    fn the_position_is_continuous_where_the_series_hands_over_to_the_exponential() {
        // Either side of k t = 1e-4 the two branches must agree with the exact expression
        // (evaluated in wide precision by expanding it one term further than the series).
        let env = Environment::new(Drag::Linear { k_per_s: 0.5 }, Vector3::zeros());
        let s0 = start(Vector3::new(5.0, 0.0, 0.0));
        for t in [0.99999e-4 / 0.5, 1.00001e-4 / 0.5] {
            let s = state_at(&env, &s0, t).unwrap();
            let x = 0.5 * t;
            let exact_fall =
                env.gravity_m_s2 * t * t * (0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0);
            assert!(
                (s.position_ned_m.z - (-20.0 + exact_fall)).abs() < 1e-13,
                "{t}"
            );
            let exact_run = 5.0 * t * (1.0 - x / 2.0 + x * x / 6.0 - x * x * x / 24.0);
            assert!((s.position_ned_m.x - exact_run).abs() < 1e-13, "{t}");
        }
    }

    #[test]
    fn a_long_fall_reaches_terminal_velocity_with_the_wind() {
        let wind = Vector3::new(3.0, -1.0, 0.0);
        let env = Environment::new(Drag::Linear { k_per_s: 0.8 }, wind);
        let s = state_at(&env, &start(Vector3::new(10.0, 0.0, 0.0)), 60.0).unwrap();
        let terminal = wind + Vector3::new(0.0, 0.0, env.gravity_m_s2 / 0.8);
        assert!((s.velocity_ned_m_s - terminal).norm() < 1e-9);
    }
}
