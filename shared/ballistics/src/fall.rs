//! Time of fall t_f and impact point (paper 2.2: "the time t_f can be numerically obtained by
//! integrating eq 1"). With linear drag or none, the closed form's height is solved for the
//! ground by safeguarded Newton iteration; with quadratic drag, RK4 finds the crossing.

use crate::integrate::rk4_until_ground;
use crate::{closed_form, Drag, Environment, PayloadState};

/// Falls longer than this are not credible for a release and are refused.
pub const MAX_FALL_S: f64 = 120.0;
/// Step of the numerical fall for quadratic drag.
pub const RK4_STEP_S: f64 = 0.005;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impact {
    /// Seconds from release to ground contact.
    pub fall_time_s: f64,
    pub position_ned_m: nalgebra::Vector3<f64>,
    pub velocity_ned_m_s: nalgebra::Vector3<f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FallError {
    #[error("release point is {above_m:.2} m above the ground: it must be above it")]
    NotAboveGround { above_m: f64 },
    #[error("non-finite input: {what}")]
    NotFinite { what: &'static str },
    #[error("the payload does not reach the ground within {MAX_FALL_S} s")]
    TooLong,
}

/// Where and when a payload released in state `release` hits flat ground at `ground_down_m`
/// (NED down coordinate of the ground).
pub fn impact(
    env: &Environment,
    release: &PayloadState,
    ground_down_m: f64,
) -> Result<Impact, FallError> {
    let finite = release
        .position_ned_m
        .iter()
        .chain(release.velocity_ned_m_s.iter())
        .all(|v| v.is_finite());
    if !finite || !ground_down_m.is_finite() {
        return Err(FallError::NotFinite {
            what: "release state or ground",
        });
    }
    let above = ground_down_m - release.position_ned_m.z;
    if above <= 0.0 {
        return Err(FallError::NotAboveGround { above_m: above });
    }
    match env.drag {
        Drag::Quadratic { .. } => {
            let crossing = rk4_until_ground(env, release, ground_down_m, RK4_STEP_S, MAX_FALL_S)
                .ok_or(FallError::TooLong)?;
            Ok(Impact {
                fall_time_s: crossing.time_s,
                position_ned_m: crossing.state.position_ned_m,
                velocity_ned_m_s: crossing.state.velocity_ned_m_s,
            })
        }
        Drag::None | Drag::Linear { .. } => closed_form_impact(env, release, ground_down_m),
    }
}

fn closed_form_impact(
    env: &Environment,
    release: &PayloadState,
    ground_down_m: f64,
) -> Result<Impact, FallError> {
    let state = |t: f64| closed_form::state_at(env, release, t).expect("drag with a closed form");
    let below = |t: f64| state(t).position_ned_m.z - ground_down_m;
    // Bracket: the height falls monotonically once the vertical velocity is downward, and the
    // payload is above ground at t = 0; double the bracket until it is below.
    let mut hi: f64 = 0.5;
    while below(hi) < 0.0 {
        if hi >= MAX_FALL_S {
            return Err(FallError::TooLong);
        }
        hi = (hi * 2.0).min(MAX_FALL_S);
    }
    let mut lo = 0.0;
    let mut t = hi;
    for _ in 0..100 {
        let s = state(t);
        let f = s.position_ned_m.z - ground_down_m;
        if f.abs() < 1e-12 {
            break;
        }
        if f < 0.0 {
            lo = t
        } else {
            hi = t
        }
        // Newton on the height with the closed-form vertical velocity; bisect when it leaves
        // the bracket (an upward throw has a turning point).
        let newton = t - f / s.velocity_ned_m_s.z;
        t = if newton > lo && newton < hi && s.velocity_ned_m_s.z > 0.0 {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if hi - lo < 1e-13 {
            break;
        }
    }
    let s = state(t);
    Ok(Impact {
        fall_time_s: t,
        position_ned_m: s.position_ned_m,
        velocity_ned_m_s: s.velocity_ned_m_s,
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::integrate::rk4_until_ground;

    fn release(height: f64, vx: f64, vz: f64) -> PayloadState {
        PayloadState {
            position_ned_m: Vector3::new(0.0, 0.0, -height),
            velocity_ned_m_s: Vector3::new(vx, 0.0, vz),
        }
    }

    #[test]
    fn vacuum_fall_time_is_sqrt_2h_over_g() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        for h in [1.0, 20.0, 80.0] {
            let hit = impact(&env, &release(h, 5.0, 0.0), 0.0).unwrap();
            let expected = (2.0 * h / env.gravity_m_s2).sqrt();
            assert!((hit.fall_time_s - expected).abs() < 1e-10, "{h} m");
            assert!((hit.position_ned_m.x - 5.0 * expected).abs() < 1e-9);
        }
    }

    #[test]
    fn an_upward_throw_lands_as_the_quadratic_formula_says() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        let (h, up) = (20.0, 4.0);
        let hit = impact(&env, &release(h, 0.0, -up), 0.0).unwrap();
        let g = env.gravity_m_s2;
        let expected = (up + (up * up + 2.0 * g * h).sqrt()) / g;
        assert!((hit.fall_time_s - expected).abs() < 1e-10);
    }

    #[test]
    fn linear_drag_impact_agrees_with_rk4() {
        let env = Environment::new(Drag::Linear { k_per_s: 0.2 }, Vector3::new(1.0, 2.0, 0.0));
        let start = release(60.0, 8.0, -1.0);
        let closed = impact(&env, &start, 0.0).unwrap();
        let numeric = rk4_until_ground(&env, &start, 0.0, 0.001, 60.0).unwrap();
        assert!((closed.fall_time_s - numeric.time_s).abs() < 1e-9);
        assert!((closed.position_ned_m - numeric.state.position_ned_m).norm() < 1e-8);
    }

    #[test]
    fn falls_up_to_the_limit_are_solved_and_longer_ones_refused() {
        // Vacuum: 100 s of fall is 0.5 g 100^2 of height.
        let env = Environment::new(Drag::None, Vector3::zeros());
        let h = 0.5 * env.gravity_m_s2 * 100.0 * 100.0;
        let hit = impact(&env, &release(h, 0.0, 0.0), 0.0).unwrap();
        assert!((hit.fall_time_s - 100.0).abs() < 1e-6);
        let too_long = 0.5 * env.gravity_m_s2 * 130.0 * 130.0;
        assert_eq!(
            impact(&env, &release(too_long, 0.0, 0.0), 0.0),
            Err(FallError::TooLong)
        );
    }

    #[test]
    fn a_release_at_or_below_the_ground_is_refused() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        assert!(matches!(
            impact(&env, &release(0.0, 0.0, 0.0), 0.0),
            Err(FallError::NotAboveGround { .. })
        ));
        assert!(matches!(
            impact(&env, &release(f64::NAN, 0.0, 0.0), 0.0),
            Err(FallError::NotFinite { .. })
        ));
    }
}
