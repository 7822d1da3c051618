//! Paper eq 1 integrated numerically: classical fourth-order Runge-Kutta. It serves quadratic
//! drag, which has no closed form, and checks the closed form where there is one.

use crate::{Environment, PayloadState};

/// One RK4 step of `dt` seconds.
pub fn rk4_step(env: &Environment, s: &PayloadState, dt: f64) -> PayloadState {
    let f = |s: &PayloadState| (s.velocity_ned_m_s, env.acceleration(&s.velocity_ned_m_s));
    let shifted = |s: &PayloadState,
                   (dp, dv): (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>),
                   h: f64| PayloadState {
        position_ned_m: s.position_ned_m + dp * h,
        velocity_ned_m_s: s.velocity_ned_m_s + dv * h,
    };
    let k1 = f(s);
    let k2 = f(&shifted(s, k1, dt / 2.0));
    let k3 = f(&shifted(s, k2, dt / 2.0));
    let k4 = f(&shifted(s, k3, dt));
    PayloadState {
        position_ned_m: s.position_ned_m + (k1.0 + (k2.0 + k3.0) * 2.0 + k4.0) * (dt / 6.0),
        velocity_ned_m_s: s.velocity_ned_m_s + (k1.1 + (k2.1 + k3.1) * 2.0 + k4.1) * (dt / 6.0),
    }
}

/// Where the fall crosses the ground: the time and the state there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    pub time_s: f64,
    pub state: PayloadState,
}

/// Integrates from `initial` until the payload's down coordinate reaches `ground_down_m`, with
/// steps of `dt` and the last one cut by bisection to land on the ground within 1e-9 m.
/// `None` if it does not get there within `max_time_s`.
pub fn rk4_until_ground(
    env: &Environment,
    initial: &PayloadState,
    ground_down_m: f64,
    dt: f64,
    max_time_s: f64,
) -> Option<Crossing> {
    let above = |s: &PayloadState| ground_down_m - s.position_ned_m.z;
    if above(initial) <= 0.0 {
        return Some(Crossing {
            time_s: 0.0,
            state: *initial,
        });
    }
    let (mut t, mut s) = (0.0, *initial);
    while t < max_time_s {
        let next = rk4_step(env, &s, dt);
        if above(&next) <= 0.0 {
            // Bisect the step length: each trial is one RK4 step from the last state above.
            let (mut lo, mut hi) = (0.0, dt);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if above(&rk4_step(env, &s, mid)) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
                if hi - lo < 1e-12 {
                    break;
                }
            }
            return Some(Crossing {
                time_s: t + hi,
                state: rk4_step(env, &s, hi),
            });
        }
        t += dt;
        s = next;
    }
    None
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::{closed_form, Drag};

    #[test]
    fn rk4_agrees_with_the_closed_form_of_eq_1() {
        let env = Environment::new(Drag::Linear { k_per_s: 0.3 }, Vector3::new(2.0, -1.0, 0.5));
        let initial = PayloadState {
            position_ned_m: Vector3::new(1.0, 2.0, -40.0),
            velocity_ned_m_s: Vector3::new(8.0, 3.0, -1.0),
        };
        let mut s = initial;
        for _ in 0..300 {
            s = rk4_step(&env, &s, 0.01);
        }
        let exact = closed_form::state_at(&env, &initial, 3.0).unwrap();
        assert!((s.position_ned_m - exact.position_ned_m).norm() < 1e-9);
        assert!((s.velocity_ned_m_s - exact.velocity_ned_m_s).norm() < 1e-9);
    }

    #[test]
    fn quadratic_drag_matches_the_closed_form_of_a_vertical_fall() {
        // Dropped from rest in still air: v(t) = sqrt(g/c) tanh(t sqrt(gc)),
        // fallen distance ln(cosh(t sqrt(gc))) / c.
        let c = 0.02;
        let env = Environment::new(Drag::Quadratic { c_per_m: c }, Vector3::zeros());
        let initial = PayloadState {
            position_ned_m: Vector3::zeros(),
            velocity_ned_m_s: Vector3::zeros(),
        };
        let mut s = initial;
        for _ in 0..400 {
            s = rk4_step(&env, &s, 0.01);
        }
        let (g, t) = (env.gravity_m_s2, 4.0);
        let rate = (g * c).sqrt();
        assert!((s.velocity_ned_m_s.z - (g / c).sqrt() * (t * rate).tanh()).abs() < 1e-8);
        assert!((s.position_ned_m.z - (t * rate).cosh().ln() / c).abs() < 1e-8);
    }

    #[test]
    fn the_ground_crossing_lands_on_the_ground() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        let initial = PayloadState {
            position_ned_m: Vector3::new(0.0, 0.0, -20.0),
            velocity_ned_m_s: Vector3::new(5.0, 0.0, 0.0),
        };
        let crossing = rk4_until_ground(&env, &initial, 0.0, 0.02, 60.0).unwrap();
        let vacuum_fall = (2.0 * 20.0 / env.gravity_m_s2).sqrt();
        assert!((crossing.time_s - vacuum_fall).abs() < 1e-9);
        assert!(crossing.state.position_ned_m.z.abs() < 1e-9);
        assert!((crossing.state.position_ned_m.x - 5.0 * vacuum_fall).abs() < 1e-8);
    }
}
