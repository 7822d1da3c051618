//! A rate-commanded gimbal servo: first-order lag on the rate, rate and joint limits, and angle
//! feedback with noise and quantisation, as the controller sees it.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use trackdrop_geometry::frames::wrap_pi;

use crate::{GimbalJoints, Rates};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoModel {
    /// Time constant of the rate response.
    pub time_constant_s: f64,
    /// Per joint.
    pub max_rate_rad_s: f64,
    pub min_tilt_rad: f64,
    pub max_tilt_rad: f64,
    /// One-sigma noise of the angle feedback.
    pub feedback_noise_rad: f64,
    /// Resolution of the angle feedback (0: none).
    pub feedback_quantum_rad: f64,
}

impl Default for ServoModel {
    fn default() -> Self {
        Self {
            time_constant_s: 0.05,
            max_rate_rad_s: 0.5,
            min_tilt_rad: 0.0,
            max_tilt_rad: 1.5,
            feedback_noise_rad: 0.0,
            feedback_quantum_rad: 0.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ServoState {
    pub angles: GimbalJoints,
    pub rates: Rates,
}

impl ServoModel {
    /// Advances by `dt` under the command `command` (held over the step).
    pub fn step(&self, state: &ServoState, command: Rates, dt_s: f64) -> ServoState {
        // Exact discretisation of the lag for a command held over the step.
        let blend = 1.0 - (-dt_s / self.time_constant_s).exp();
        let limit = |v: f64| v.clamp(-self.max_rate_rad_s, self.max_rate_rad_s);
        let follow = |rate: f64, wanted: f64| limit(rate + (limit(wanted) - rate) * blend);
        let yaw_rate = follow(state.rates.yaw_rad_s, command.yaw_rad_s);
        let mut tilt_rate = follow(state.rates.tilt_rad_s, command.tilt_rad_s);
        // Trapezoidal integration of the angle over the step.
        let yaw = state.angles.yaw_rad + 0.5 * (state.rates.yaw_rad_s + yaw_rate) * dt_s;
        let mut tilt = state.angles.tilt_rad + 0.5 * (state.rates.tilt_rad_s + tilt_rate) * dt_s;
        if tilt <= self.min_tilt_rad || tilt >= self.max_tilt_rad {
            tilt = tilt.clamp(self.min_tilt_rad, self.max_tilt_rad);
            tilt_rate = 0.0;
        }
        ServoState {
            angles: GimbalJoints {
                yaw_rad: wrap_pi(yaw),
                tilt_rad: tilt,
            },
            rates: Rates {
                yaw_rad_s: yaw_rate,
                tilt_rad_s: tilt_rate,
            },
        }
    }

    /// The angles as the encoders report them.
    pub fn measure(&self, state: &ServoState, rng: &mut impl Rng) -> GimbalJoints {
        let mut read = |angle: f64| {
            let z: f64 = StandardNormal.sample(rng);
            let noisy = angle + self.feedback_noise_rad * z;
            if self.feedback_quantum_rad > 0.0 {
                (noisy / self.feedback_quantum_rad).round() * self.feedback_quantum_rad
            } else {
                noisy
            }
        };
        GimbalJoints {
            yaw_rad: read(state.angles.yaw_rad),
            tilt_rad: read(state.angles.tilt_rad),
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn a_step_command_is_followed_with_the_first_order_lag() {
        let servo = ServoModel {
            max_rate_rad_s: 10.0,
            ..Default::default()
        };
        let mut state = ServoState::default();
        let command = Rates {
            yaw_rad_s: 0.4,
            tilt_rad_s: 0.0,
        };
        let dt = 0.001;
        for _ in 0..50 {
            state = servo.step(&state, command, dt);
        }
        // After one time constant: 1 - 1/e of the step.
        let expected = 0.4 * (1.0 - (-1.0f64).exp());
        assert!((state.rates.yaw_rad_s - expected).abs() < 1e-9);
    }

    #[test]
    fn rates_and_tilt_stay_within_their_limits() {
        let servo = ServoModel::default();
        let mut state = ServoState::default();
        for _ in 0..400 {
            state = servo.step(
                &state,
                Rates {
                    yaw_rad_s: 5.0,
                    tilt_rad_s: 5.0,
                },
                0.05,
            );
            assert!(state.rates.yaw_rad_s.abs() <= servo.max_rate_rad_s + 1e-12);
            assert!(state.angles.tilt_rad <= servo.max_tilt_rad);
        }
        assert_eq!(state.angles.tilt_rad, servo.max_tilt_rad);
        assert!(state.angles.yaw_rad.abs() <= std::f64::consts::PI);
    }

    #[test]
    fn feedback_is_quantised_and_noisy_as_configured() {
        let servo = ServoModel {
            feedback_noise_rad: 0.001,
            feedback_quantum_rad: 0.01,
            ..Default::default()
        };
        let state = ServoState {
            angles: GimbalJoints {
                yaw_rad: 0.123,
                tilt_rad: 0.4567,
            },
            ..Default::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let read = servo.measure(&state, &mut rng);
        assert!(((read.yaw_rad / 0.01).round() * 0.01 - read.yaw_rad).abs() < 1e-12);
        assert!((read.yaw_rad - 0.12).abs() < 0.011);
    }
}
