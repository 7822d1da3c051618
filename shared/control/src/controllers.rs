use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use trackdrop_geometry::frames::wrap_pi;

use crate::{GimbalJoints, TrackingPlane};

/// Joint rate command (yaw, tilt), rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Rates {
    pub yaw_rad_s: f64,
    pub tilt_rad_s: f64,
}

impl Rates {
    fn from_vector(v: Vector2<f64>) -> Self {
        Self {
            yaw_rad_s: v.x,
            tilt_rad_s: v.y,
        }
    }

    pub fn as_vector(&self) -> Vector2<f64> {
        Vector2::new(self.yaw_rad_s, self.tilt_rad_s)
    }
}

/// What a controller sees at each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingInput {
    /// Measured joint angles.
    pub angles: GimbalJoints,
    /// Where the line of sight to the target meets the tracking plane (P_target).
    pub target_point_m: Vector2<f64>,
    /// The target's velocity seen on the plane (V_target).
    pub target_velocity_m_s: Vector2<f64>,
    /// Time since the previous step.
    pub dt_s: f64,
}

pub trait Controller {
    fn command(&mut self, plane: &TrackingPlane, input: &TrackingInput) -> Rates;
}

/// Eq 27 and 29: `sat(x) = min(1, x)` scales a vector down to a maximum norm, keeping its
/// direction.
fn saturate(v: Vector2<f64>, max_norm: f64) -> Vector2<f64> {
    // A NaN from a corrupt input must not reach the motors: hold instead.
    if !v.iter().all(|x| x.is_finite()) {
        return Vector2::zeros();
    }
    let norm = v.norm();
    if norm > max_norm && norm > 0.0 {
        v * (max_norm / norm)
    } else {
        v
    }
}

/// The paper's controller: feedforward-proportional velocity on the tracking plane, mapped to
/// joint rates by damped least squares (eqs 26-29).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DampedJacobian {
    /// Kp of eq 26, 1/s.
    pub kp_per_s: f64,
    /// V_max of eq 27, on the plane, m/s.
    pub max_speed_m_s: f64,
    /// lambda of eq 28, in metres like J's entries; 0 is the undamped pseudo-inverse.
    pub damping_m: f64,
    /// omega_max of eq 29, rad/s.
    pub max_rate_rad_s: f64,
}

impl DampedJacobian {
    /// The same controller with lambda = 0: the pseudo-inverse baseline, which the damping is
    /// there to beat near the singularity.
    pub fn undamped(self) -> Self {
        Self {
            damping_m: 0.0,
            ..self
        }
    }

    /// Eqs 26-27: `V_cmd = sat(V_max / |V_desire|) V_desire`,
    /// `V_desire = Kp (P_target - P_gimbal) + V_target`.
    pub fn desired_velocity(&self, plane: &TrackingPlane, input: &TrackingInput) -> Vector2<f64> {
        let error = input.target_point_m - plane.point(input.angles);
        saturate(
            error * self.kp_per_s + input.target_velocity_m_s,
            self.max_speed_m_s,
        )
    }

    /// `J^T (J J^T + lambda^2 I)^-1`; with lambda = 0, the Moore-Penrose pseudo-inverse (which
    /// exists at the singularity too, where the plain inverse does not).
    fn inverse(&self, j: &Matrix2<f64>) -> Matrix2<f64> {
        if self.damping_m > 0.0 {
            let damped = j * j.transpose() + Matrix2::identity() * self.damping_m.powi(2);
            let inverse = damped
                .try_inverse()
                .expect("J J^T + lambda^2 I is positive definite");
            j.transpose() * inverse
        } else {
            j.pseudo_inverse(1e-12).expect("SVD of a finite 2x2 matrix")
        }
    }
}

impl Controller for DampedJacobian {
    /// Eqs 28-29.
    fn command(&mut self, plane: &TrackingPlane, input: &TrackingInput) -> Rates {
        let v_cmd = self.desired_velocity(plane, input);
        let omega = self.inverse(&plane.jacobian(input.angles)) * v_cmd;
        Rates::from_vector(saturate(omega, self.max_rate_rad_s))
    }
}

/// The paper's [12]: PD control of the joint angles toward the angles that point at the target,
/// rate-limited like the others. Near nadir the target's yaw swings fast, which is what the
/// plane controller avoids.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdAngle {
    pub kp_per_s: f64,
    /// Derivative gain, s/s (dimensionless).
    pub kd: f64,
    pub max_rate_rad_s: f64,
    #[serde(skip)]
    pub previous_error: Option<(f64, f64)>,
}

impl Controller for PdAngle {
    fn command(&mut self, plane: &TrackingPlane, input: &TrackingInput) -> Rates {
        let wanted = plane.angles_of(input.target_point_m, input.angles.yaw_rad);
        let error = (
            wrap_pi(wanted.yaw_rad - input.angles.yaw_rad),
            wanted.tilt_rad - input.angles.tilt_rad,
        );
        let derivative = match self.previous_error {
            Some(previous) if input.dt_s > 0.0 => (
                wrap_pi(error.0 - previous.0) / input.dt_s,
                (error.1 - previous.1) / input.dt_s,
            ),
            _ => (0.0, 0.0),
        };
        self.previous_error = Some(error);
        let rates = Vector2::new(
            self.kp_per_s * error.0 + self.kd * derivative.0,
            self.kp_per_s * error.1 + self.kd * derivative.1,
        );
        Rates::from_vector(saturate(rates, self.max_rate_rad_s))
    }
}

/// The controllers, by name, for configs and evaluations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ControllerKind {
    DampedJacobian(DampedJacobian),
    PdAngle(PdAngle),
}

impl Controller for ControllerKind {
    fn command(&mut self, plane: &TrackingPlane, input: &TrackingInput) -> Rates {
        match self {
            ControllerKind::DampedJacobian(c) => c.command(plane, input),
            ControllerKind::PdAngle(c) => c.command(plane, input),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLANE: TrackingPlane = TrackingPlane { distance_m: 10.0 };

    fn controller() -> DampedJacobian {
        DampedJacobian {
            kp_per_s: 2.0,
            max_speed_m_s: 5.0,
            damping_m: 0.5,
            max_rate_rad_s: 0.5,
        }
    }

    fn input(angles: GimbalJoints, target: Vector2<f64>, velocity: Vector2<f64>) -> TrackingInput {
        TrackingInput {
            angles,
            target_point_m: target,
            target_velocity_m_s: velocity,
            dt_s: 0.05,
        }
    }

    #[test]
    fn far_from_the_singularity_the_command_moves_the_point_at_the_desired_velocity() {
        let angles = GimbalJoints {
            yaw_rad: 0.3,
            tilt_rad: 0.6,
        };
        let here = PLANE.point(angles);
        let c = DampedJacobian {
            damping_m: 0.01,
            max_rate_rad_s: 10.0,
            ..controller()
        };
        let i = input(
            angles,
            here + Vector2::new(0.2, -0.1),
            Vector2::new(0.3, 0.1),
        );
        let rates = c.clone().command(&PLANE, &i).as_vector();
        let achieved = PLANE.velocity(angles, rates);
        let desired = c.desired_velocity(&PLANE, &i);
        assert!(
            (achieved - desired).norm() < 1e-3 * desired.norm(),
            "{achieved} vs {desired}"
        );
    }

    #[test]
    fn the_desired_velocity_is_saturated_at_v_max_keeping_its_direction() {
        let angles = GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 0.5,
        };
        let i = input(angles, Vector2::new(100.0, 100.0), Vector2::zeros());
        let v = controller().desired_velocity(&PLANE, &i);
        let error = i.target_point_m - PLANE.point(angles);
        assert!((v.norm() - 5.0).abs() < 1e-12);
        assert!((v.normalize() - error.normalize()).norm() < 1e-12);
    }

    #[test]
    fn rates_never_exceed_the_limit_even_at_the_singularity() {
        let at_nadir = GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 0.0,
        };
        for mut c in [controller(), controller().undamped()] {
            let rates = c.command(
                &PLANE,
                &input(at_nadir, Vector2::new(0.01, 3.0), Vector2::new(1.0, 0.0)),
            );
            assert!(rates.as_vector().norm() <= 0.5 + 1e-12);
        }
    }

    #[test]
    fn damping_bounds_the_gain_near_nadir_where_the_pseudo_inverse_explodes() {
        let near = GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 1e-4,
        };
        let i = input(
            near,
            PLANE.point(near) + Vector2::new(0.0, 0.01),
            Vector2::zeros(),
        );
        let unlimited = |c: DampedJacobian| DampedJacobian {
            max_rate_rad_s: f64::INFINITY,
            ..c
        };
        let damped = unlimited(controller())
            .command(&PLANE, &i)
            .as_vector()
            .norm();
        let undamped = unlimited(controller().undamped())
            .command(&PLANE, &i)
            .as_vector()
            .norm();
        // The yaw needed to move sideways at tilt 1e-4 is ~1/(L tan tilt): huge undamped.
        assert!(undamped > 100.0 * damped, "{undamped} vs {damped}");
    }

    #[test]
    fn a_non_finite_input_commands_no_motion() {
        let angles = GimbalJoints {
            yaw_rad: 0.2,
            tilt_rad: 0.4,
        };
        let bad = input(angles, Vector2::new(f64::NAN, 1.0), Vector2::zeros());
        assert_eq!(controller().command(&PLANE, &bad), Rates::default());
        let mut pd = PdAngle {
            kp_per_s: 1.0,
            kd: 0.1,
            max_rate_rad_s: 0.5,
            previous_error: None,
        };
        assert_eq!(pd.command(&PLANE, &bad), Rates::default());
    }

    #[test]
    fn pd_turns_the_short_way_round() {
        let mut pd = PdAngle {
            kp_per_s: 1.0,
            kd: 0.0,
            max_rate_rad_s: 10.0,
            previous_error: None,
        };
        let angles = GimbalJoints {
            yaw_rad: 3.0,
            tilt_rad: 0.5,
        };
        let target = PLANE.point(GimbalJoints {
            yaw_rad: -3.0,
            tilt_rad: 0.5,
        });
        let rates = pd.command(&PLANE, &input(angles, target, Vector2::zeros()));
        let short_way = std::f64::consts::TAU - 6.0;
        assert!(
            (rates.yaw_rad_s - short_way).abs() < 1e-9,
            "{}",
            rates.yaw_rad_s
        );
    }
}
