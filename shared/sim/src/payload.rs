//! The payload: carried until released, then falling under the ballistics crate's model through
//! the simulated wind, until it meets the ground; the impact is kept with the miss distance to
//! where the target was at that moment.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trackdrop_ballistics::integrate::rk4_step;
use trackdrop_ballistics::{Drag, Environment, PayloadState, STANDARD_GRAVITY_M_S2};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImpactRecord {
    pub released_at_s: f64,
    pub release_point_ned_m: Vector3<f64>,
    pub time_s: f64,
    pub point_ned_m: Vector3<f64>,
    pub target_ned_m: Vector3<f64>,
    /// Horizontal distance from the impact to the target.
    pub miss_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Payload {
    Carried,
    Falling {
        released_at_s: f64,
        release_point_ned_m: Vector3<f64>,
        state: PayloadState,
    },
    Landed(ImpactRecord),
}

impl Payload {
    /// Lets go with the carrier's position and velocity (a gripper opens; no push).
    pub fn release(
        &mut self,
        t_s: f64,
        position_ned_m: Vector3<f64>,
        velocity_ned_m_s: Vector3<f64>,
    ) {
        if matches!(self, Payload::Carried) {
            *self = Payload::Falling {
                released_at_s: t_s,
                release_point_ned_m: position_ned_m,
                state: PayloadState {
                    position_ned_m,
                    velocity_ned_m_s,
                },
            };
        }
    }

    /// Advances a falling payload by `dt_s` to time `t_s` (the end of the step) through
    /// `wind_ned_m_s`; lands it when it meets `ground_down_m`, interpolating the moment within
    /// the step and taking the target's position there from `target_at`.
    pub fn step(
        &mut self,
        drag: Drag,
        wind_ned_m_s: Vector3<f64>,
        ground_down_m: f64,
        t_s: f64,
        dt_s: f64,
        target_at: impl Fn(f64) -> Vector3<f64>,
    ) {
        let Payload::Falling {
            released_at_s,
            release_point_ned_m,
            state,
        } = *self
        else {
            return;
        };
        let env = Environment {
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            drag,
            wind_ned_m_s,
        };
        let next = rk4_step(&env, &state, dt_s);
        if next.position_ned_m.z < ground_down_m {
            *self = Payload::Falling {
                released_at_s,
                release_point_ned_m,
                state: next,
            };
            return;
        }
        let before = ground_down_m - state.position_ned_m.z;
        let fraction = before / (next.position_ned_m.z - state.position_ned_m.z);
        let point = state.position_ned_m.lerp(&next.position_ned_m, fraction);
        let time_s = t_s - dt_s * (1.0 - fraction);
        let target = target_at(time_s);
        *self = Payload::Landed(ImpactRecord {
            released_at_s,
            release_point_ned_m,
            time_s,
            point_ned_m: point,
            target_ned_m: target,
            miss_m: (point - target).xy().norm(),
        });
    }

    pub fn position_ned_m(&self) -> Option<Vector3<f64>> {
        match self {
            Payload::Carried => None,
            Payload::Falling { state, .. } => Some(state.position_ned_m),
            Payload::Landed(impact) => Some(impact.point_ned_m),
        }
    }

    pub fn impact(&self) -> Option<&ImpactRecord> {
        match self {
            Payload::Landed(impact) => Some(impact),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use trackdrop_ballistics::closed_form::state_at;

    use super::*;

    #[test]
    fn the_fall_matches_the_closed_form_with_linear_drag() {
        let drag = Drag::Linear { k_per_s: 0.3 };
        let wind = Vector3::new(1.0, -2.0, 0.0);
        let start = Vector3::new(0.0, 0.0, -20.0);
        let velocity = Vector3::new(4.0, 1.0, 0.0);
        let mut payload = Payload::Carried;
        payload.release(0.0, start, velocity);
        let dt = 0.005;
        let mut t = 0.0;
        while payload.impact().is_none() {
            t += dt;
            payload.step(drag, wind, 0.0, t, dt, |_| Vector3::zeros());
            if let Payload::Falling { state, .. } = payload {
                let expected = state_at(
                    &Environment::new(drag, wind),
                    &PayloadState {
                        position_ned_m: start,
                        velocity_ned_m_s: velocity,
                    },
                    t,
                )
                .unwrap();
                assert!((state.position_ned_m - expected.position_ned_m).norm() < 1e-6);
            }
            assert!(t < 10.0);
        }
        let impact = payload.impact().unwrap();
        assert!(impact.point_ned_m.z.abs() < 1e-3);
        // The landing spot is that of the closed form at the impact time.
        let expected = state_at(
            &Environment::new(drag, wind),
            &PayloadState {
                position_ned_m: start,
                velocity_ned_m_s: velocity,
            },
            impact.time_s,
        )
        .unwrap();
        assert!((impact.point_ned_m.xy() - expected.position_ned_m.xy()).norm() < 1e-3);
        assert!((impact.miss_m - impact.point_ned_m.xy().norm()).abs() < 1e-12);
    }

    #[test]
    fn in_vacuum_it_lands_where_a_parabola_does() {
        let mut payload = Payload::Carried;
        payload.release(
            1.0,
            Vector3::new(0.0, 0.0, -20.0),
            Vector3::new(3.0, 0.0, 0.0),
        );
        let dt = 0.01;
        let mut t = 1.0;
        while payload.impact().is_none() {
            t += dt;
            payload.step(Drag::None, Vector3::zeros(), 0.0, t, dt, |_| {
                Vector3::zeros()
            });
        }
        let fall = (2.0 * 20.0 / STANDARD_GRAVITY_M_S2).sqrt();
        let impact = payload.impact().unwrap();
        assert!((impact.time_s - 1.0 - fall).abs() < 1e-4);
        assert!((impact.point_ned_m.x - 3.0 * fall).abs() < 1e-3);
        // A second release does nothing: there is one payload.
        payload.release(9.0, Vector3::zeros(), Vector3::zeros());
        assert!(payload.impact().is_some());
    }
}
