//! The multirotor as a point mass that follows velocity or position setpoints through a
//! first-order lag with speed and acceleration limits. Its attitude follows the acceleration
//! (the thrust has to point along it against gravity) as fast as an attitude controller would
//! turn the airframe, plus a vibration that gives the body rates, and with them the paper's
//! pitch rate w_p, something to be wrong about. The point mass does not wait for the tilt: for
//! the tenths of a second the airframe takes to turn after a setpoint step, it accelerates where
//! the thrust does not yet point, which keeps the velocity response the exact first-order lag.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use trackdrop_ballistics::STANDARD_GRAVITY_M_S2;
use trackdrop_geometry::frames::{ned_from_body_euler, wrap_pi};

/// What the vehicle is asked to do; the autopilot's guided-mode setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Setpoint {
    /// Hold the current position (loiter).
    Hold,
    Velocity {
        velocity_ned_m_s: Vector3<f64>,
        yaw_rad: Option<f64>,
    },
    Position {
        position_ned_m: Vector3<f64>,
        yaw_rad: Option<f64>,
    },
}

impl Setpoint {
    /// The heading asked for, if any.
    pub fn yaw_rad(&self) -> Option<f64> {
        match *self {
            Setpoint::Hold => None,
            Setpoint::Velocity { yaw_rad, .. } | Setpoint::Position { yaw_rad, .. } => yaw_rad,
        }
    }

    /// The same setpoint with the heading `yaw_rad` (a hold keeps its heading).
    pub fn with_yaw(self, yaw: f64) -> Self {
        match self {
            Setpoint::Hold => Setpoint::Hold,
            Setpoint::Velocity {
                velocity_ned_m_s, ..
            } => Setpoint::Velocity {
                velocity_ned_m_s,
                yaw_rad: Some(yaw),
            },
            Setpoint::Position { position_ned_m, .. } => Setpoint::Position {
                position_ned_m,
                yaw_rad: Some(yaw),
            },
        }
    }
}

/// Vibration of the airframe about roll and pitch: a tone plus white noise on the rates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vibration {
    pub amplitude_rad: f64,
    pub frequency_hz: f64,
    /// Random walk of the vibration angle, per square root of a second.
    pub noise_rad_per_sqrt_s: f64,
}

impl Default for Vibration {
    fn default() -> Self {
        Self {
            amplitude_rad: 0.01,
            frequency_hz: 1.5,
            noise_rad_per_sqrt_s: 0.002,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleModel {
    /// Time constant of the velocity response.
    pub velocity_time_constant_s: f64,
    pub max_horizontal_speed_m_s: f64,
    pub max_vertical_speed_m_s: f64,
    pub max_acceleration_m_s2: f64,
    /// Position error to commanded velocity.
    pub position_gain_per_s: f64,
    pub max_yaw_rate_rad_s: f64,
    /// How fast the airframe turns toward the attitude the acceleration needs. Without it a
    /// step in the setpoint would tilt the airframe within one step, tens of rad/s.
    pub max_attitude_rate_rad_s: f64,
    pub vibration: Vibration,
}

impl Default for VehicleModel {
    fn default() -> Self {
        Self {
            velocity_time_constant_s: 0.8,
            max_horizontal_speed_m_s: 12.0,
            max_vertical_speed_m_s: 3.0,
            max_acceleration_m_s2: 4.0,
            // With the 0.8 s lag: k tau = 0.24, just over-damped, so no overshoot.
            position_gain_per_s: 0.3,
            max_yaw_rate_rad_s: 1.0,
            max_attitude_rate_rad_s: 3.0,
            vibration: Vibration::default(),
        }
    }
}

/// The vehicle's true state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub acceleration_ned_m_s2: Vector3<f64>,
    pub yaw_rad: f64,
    /// The random part of the vibration, (roll, pitch).
    pub vibration_walk_rad: (f64, f64),
    /// The attitude without the vibration: where the thrust axis points.
    pub ned_from_thrust: UnitQuaternion<f64>,
    pub ned_from_body: UnitQuaternion<f64>,
    /// FRD body rates, from the change of attitude over the last step.
    pub body_rates_rad_s: Vector3<f64>,
}

impl VehicleState {
    pub fn at_rest(position_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            position_ned_m,
            velocity_ned_m_s: Vector3::zeros(),
            acceleration_ned_m_s2: Vector3::zeros(),
            yaw_rad,
            vibration_walk_rad: (0.0, 0.0),
            ned_from_thrust: ned_from_body_euler(0.0, 0.0, yaw_rad),
            ned_from_body: ned_from_body_euler(0.0, 0.0, yaw_rad),
            body_rates_rad_s: Vector3::zeros(),
        }
    }
}

impl VehicleModel {
    fn limit_velocity(&self, v: Vector3<f64>) -> Vector3<f64> {
        let horizontal = v.xy();
        let speed = horizontal.norm();
        let scale = if speed > self.max_horizontal_speed_m_s {
            self.max_horizontal_speed_m_s / speed
        } else {
            1.0
        };
        Vector3::new(
            horizontal.x * scale,
            horizontal.y * scale,
            v.z.clamp(-self.max_vertical_speed_m_s, self.max_vertical_speed_m_s),
        )
    }

    /// The velocity the vehicle wants under `setpoint` (before its lag), as an autopilot's
    /// position controller's desired velocity.
    pub fn desired_velocity(&self, state: &VehicleState, setpoint: &Setpoint) -> Vector3<f64> {
        self.wanted(state, setpoint).0
    }

    /// The velocity the vehicle wants under `setpoint`, and the heading it wants.
    fn wanted(&self, state: &VehicleState, setpoint: &Setpoint) -> (Vector3<f64>, f64) {
        let (velocity, yaw) = match *setpoint {
            Setpoint::Hold => (Vector3::zeros(), None),
            Setpoint::Velocity {
                velocity_ned_m_s,
                yaw_rad,
            } => (velocity_ned_m_s, yaw_rad),
            Setpoint::Position {
                position_ned_m,
                yaw_rad,
            } => (
                (position_ned_m - state.position_ned_m) * self.position_gain_per_s,
                yaw_rad,
            ),
        };
        (self.limit_velocity(velocity), yaw.unwrap_or(state.yaw_rad))
    }

    /// Advances by `dt_s` at simulated time `t_s` (the end of the step).
    pub fn step(
        &self,
        state: &VehicleState,
        setpoint: &Setpoint,
        t_s: f64,
        dt_s: f64,
        rng: &mut impl Rng,
    ) -> VehicleState {
        let (wanted, wanted_yaw) = self.wanted(state, setpoint);
        // The exact response of the lag to a velocity held over the step, then the limit.
        let lagged = wanted
            + (state.velocity_ned_m_s - wanted) * (-dt_s / self.velocity_time_constant_s).exp();
        let mut acceleration = (lagged - state.velocity_ned_m_s) / dt_s;
        if acceleration.norm() > self.max_acceleration_m_s2 {
            acceleration *= self.max_acceleration_m_s2 / acceleration.norm();
        }
        let velocity = state.velocity_ned_m_s + acceleration * dt_s;
        let position = state.position_ned_m + (state.velocity_ned_m_s + velocity) * (0.5 * dt_s);
        let max_turn = self.max_yaw_rate_rad_s * dt_s;
        let yaw =
            wrap_pi(state.yaw_rad + wrap_pi(wanted_yaw - state.yaw_rad).clamp(-max_turn, max_turn));

        let walk = self.vibration.noise_rad_per_sqrt_s * dt_s.sqrt();
        let mut step_walk = |angle: f64| {
            let z: f64 = StandardNormal.sample(rng);
            // A slow pull back keeps the walk from drifting away over a long run.
            angle * (1.0 - dt_s) + walk * z
        };
        let vibration_walk_rad = (
            step_walk(state.vibration_walk_rad.0),
            step_walk(state.vibration_walk_rad.1),
        );
        let phase = std::f64::consts::TAU * self.vibration.frequency_hz * t_s;
        let shake = ned_from_body_euler(
            self.vibration.amplitude_rad * (1.3 * phase).sin() * 0.5 + vibration_walk_rad.0,
            self.vibration.amplitude_rad * phase.sin() + vibration_walk_rad.1,
            0.0,
        );
        let ned_from_thrust = turn_toward(
            &state.ned_from_thrust,
            &tilt_for(&acceleration, yaw),
            self.max_attitude_rate_rad_s * dt_s,
        );
        let ned_from_body = ned_from_thrust * shake;
        let body_rates_rad_s = (state.ned_from_body.inverse() * ned_from_body).scaled_axis() / dt_s;
        VehicleState {
            position_ned_m: position,
            velocity_ned_m_s: velocity,
            acceleration_ned_m_s2: acceleration,
            yaw_rad: yaw,
            vibration_walk_rad,
            ned_from_thrust,
            ned_from_body,
            body_rates_rad_s,
        }
    }
}

/// `from` turned toward `to` by at most `max_angle_rad`.
fn turn_toward(
    from: &UnitQuaternion<f64>,
    to: &UnitQuaternion<f64>,
    max_angle_rad: f64,
) -> UnitQuaternion<f64> {
    let angle = from.angle_to(to);
    if angle <= max_angle_rad {
        return *to;
    }
    // nalgebra takes the shorter way round; it declines only for attitudes closer than about
    // 2e-9 rad, which the test above has already returned.
    from.try_slerp(to, max_angle_rad / angle, 1e-9)
        .unwrap_or(*to)
}

/// The attitude whose thrust axis (body -z) produces `acceleration` against gravity, with the
/// nose at `yaw_rad`.
pub fn tilt_for(acceleration_ned_m_s2: &Vector3<f64>, yaw_rad: f64) -> UnitQuaternion<f64> {
    let thrust = acceleration_ned_m_s2 - Vector3::new(0.0, 0.0, STANDARD_GRAVITY_M_S2);
    let z_body = -thrust.normalize();
    let heading = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
    let y_body = z_body.cross(&heading).normalize();
    let x_body = y_body.cross(&z_body);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[
        x_body, y_body, z_body,
    ]))
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn quiet() -> VehicleModel {
        VehicleModel {
            vibration: Vibration {
                amplitude_rad: 0.0,
                frequency_hz: 0.0,
                noise_rad_per_sqrt_s: 0.0,
            },
            max_acceleration_m_s2: 1e9,
            ..Default::default()
        }
    }

    fn fly(model: &VehicleModel, setpoint: Setpoint, seconds: f64) -> Vec<(f64, VehicleState)> {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let dt = 0.01;
        let mut state = VehicleState::at_rest(Vector3::new(0.0, 0.0, -20.0), 0.0);
        let mut out = vec![(0.0, state)];
        for k in 1..=(seconds / dt).round() as usize {
            let t = k as f64 * dt;
            state = model.step(&state, &setpoint, t, dt, &mut rng);
            out.push((t, state));
        }
        out
    }

    #[test]
    fn a_velocity_step_is_the_first_order_response() {
        let model = quiet();
        let v = Vector3::new(5.0, -2.0, 0.5);
        let tau = model.velocity_time_constant_s;
        let track = fly(
            &model,
            Setpoint::Velocity {
                velocity_ned_m_s: v,
                yaw_rad: None,
            },
            4.0,
        );
        for (t, s) in &track {
            let expected = v * (1.0 - (-t / tau).exp());
            assert!((s.velocity_ned_m_s - expected).norm() < 1e-9, "{t}");
            // The integral of the response: v (t - tau (1 - e^-t/tau)); trapezoids are O(dt^2).
            let travelled = v * (t - tau * (1.0 - (-t / tau).exp()));
            let moved = s.position_ned_m - Vector3::new(0.0, 0.0, -20.0);
            assert!((moved - travelled).norm() < 1e-3, "{t}");
        }
    }

    #[test]
    fn speed_and_acceleration_stay_within_their_limits() {
        let model = VehicleModel {
            max_acceleration_m_s2: 2.0,
            ..quiet()
        };
        let track = fly(
            &model,
            Setpoint::Velocity {
                velocity_ned_m_s: Vector3::new(30.0, 0.0, 10.0),
                yaw_rad: None,
            },
            20.0,
        );
        for (_, s) in &track {
            assert!(s.acceleration_ned_m_s2.norm() <= 2.0 + 1e-9);
            assert!(s.velocity_ned_m_s.xy().norm() <= model.max_horizontal_speed_m_s + 1e-9);
            assert!(s.velocity_ned_m_s.z <= model.max_vertical_speed_m_s + 1e-9);
        }
        let last = track.last().unwrap().1;
        assert!((last.velocity_ned_m_s.x - model.max_horizontal_speed_m_s).abs() < 1e-6);
    }

    #[test]
    fn a_position_setpoint_is_reached_without_overshoot() {
        let target = Vector3::new(10.0, 5.0, -25.0);
        let track = fly(
            &quiet(),
            Setpoint::Position {
                position_ned_m: target,
                yaw_rad: Some(1.0),
            },
            30.0,
        );
        let last = track.last().unwrap().1;
        assert!((last.position_ned_m - target).norm() < 0.01);
        assert!((last.yaw_rad - 1.0).abs() < 1e-9);
        assert!(track.iter().all(|(_, s)| s.position_ned_m.x <= 10.0 + 1e-6));
    }

    #[test]
    fn the_thrust_axis_carries_the_acceleration_against_gravity() {
        // Accelerating north at g tan(10 deg) needs the nose down by 10 degrees.
        let a = Vector3::new(STANDARD_GRAVITY_M_S2 * 10f64.to_radians().tan(), 0.0, 0.0);
        let (roll, pitch, yaw) = tilt_for(&a, 0.0).euler_angles();
        assert!(roll.abs() < 1e-9);
        assert!((pitch + 10f64.to_radians()).abs() < 1e-9, "{pitch}");
        assert!(yaw.abs() < 1e-9);
        // Nose turned 90 degrees right, the same acceleration is a roll to the left.
        let (roll, pitch, _) = tilt_for(&a, std::f64::consts::FRAC_PI_2).euler_angles();
        assert!(
            (roll + 10f64.to_radians()).abs() < 1e-9 && pitch.abs() < 1e-9,
            "{roll}"
        );
        let thrust = tilt_for(&a, 0.3) * -Vector3::z();
        let needed = (a - Vector3::new(0.0, 0.0, STANDARD_GRAVITY_M_S2)).normalize();
        assert!((thrust - needed).norm() < 1e-12);
    }

    #[test]
    fn the_airframe_turns_no_faster_than_its_attitude_rate() {
        let model = quiet();
        let track = fly(
            &model,
            Setpoint::Velocity {
                velocity_ned_m_s: Vector3::new(8.0, 3.0, 0.0),
                yaw_rad: None,
            },
            3.0,
        );
        let fastest = track
            .iter()
            .map(|(_, s)| s.body_rates_rad_s.norm())
            .fold(0.0, f64::max);
        assert!(fastest <= model.max_attitude_rate_rad_s + 1e-9, "{fastest}");
        // The step asks for a tilt of atan(|a| / g) at once, so the limit is what holds it.
        assert!(fastest > 0.9 * model.max_attitude_rate_rad_s, "{fastest}");
        let caught_up = |s: &VehicleState| {
            s.ned_from_body
                .angle_to(&tilt_for(&s.acceleration_ned_m_s2, s.yaw_rad))
                < 1e-9
        };
        // At rest before the step it was, trivially.
        let first = 1 + track[1..]
            .iter()
            .position(|(_, s)| caught_up(s))
            .expect("the attitude catches up");
        assert!(track[first].0 < 0.3, "{}", track[first].0);
        assert!(track[first..].iter().all(|(_, s)| caught_up(s)));
    }

    #[test]
    fn the_body_rates_are_the_vibrations_derivative() {
        let model = VehicleModel {
            vibration: Vibration {
                amplitude_rad: 0.02,
                frequency_hz: 1.0,
                noise_rad_per_sqrt_s: 0.0,
            },
            ..quiet()
        };
        let track = fly(&model, Setpoint::Hold, 3.0);
        let w = std::f64::consts::TAU;
        for (t, s) in track.iter().skip(1) {
            // d/dt of 0.02 sin(w t), at the middle of the step the rate was measured over.
            let expected = 0.02 * w * (w * (t - 0.005)).cos();
            assert!((s.body_rates_rad_s.y - expected).abs() < 2e-3, "{t}");
        }
    }
}
