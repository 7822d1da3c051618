//! The release decision's geometry (paper eqs 2-3): given the UAV and the target, each at
//! constant velocity during the short approach, find when to command the release so that the
//! payload lands as close as possible to where the target will be.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::fall::{impact, FallError, Impact};
use crate::{Environment, PayloadState};

/// Paper eq 2: the target moves at constant velocity; ours adds a constant turn rate (a
/// coordinated turn), with which eq 2 is the case of no turn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Target {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    /// Of the horizontal velocity about the down axis: positive turns north toward east
    /// (to the right), rad/s.
    #[serde(default)]
    pub turn_rate_rad_s: f64,
}

/// Below this turn (rad) over a prediction, the turn's series is used instead of its closed
/// form, whose `1 - cos` loses every digit there.
const SMALL_TURN_RAD: f64 = 1e-4;

/// How far along its starting velocity, and to the right of it, a unit speed turning at
/// `turn_rate_rad_s` goes in `t` seconds.
pub fn arc(turn_rate_rad_s: f64, t: f64) -> (f64, f64) {
    let turn = turn_rate_rad_s * t;
    if turn.abs() < SMALL_TURN_RAD {
        (t, 0.5 * turn_rate_rad_s * t * t)
    } else {
        (
            turn.sin() / turn_rate_rad_s,
            (1.0 - turn.cos()) / turn_rate_rad_s,
        )
    }
}

impl Target {
    /// `p_t(t) = p_t(0) + v_t t` without a turn; with one, the arc its velocity sweeps.
    pub fn at(&self, t: f64) -> Vector3<f64> {
        let v = self.velocity_ned_m_s;
        let (along, right) = arc(self.turn_rate_rad_s, t);
        let v_right = Vector3::new(-v.y, v.x, 0.0);
        let v_horizontal = Vector3::new(v.x, v.y, 0.0);
        self.position_ned_m
            + v_horizontal * along
            + v_right * right
            + Vector3::new(0.0, 0.0, v.z * t)
    }

    /// The velocity at `t`: turned by `turn_rate t`.
    pub fn velocity_at(&self, t: f64) -> Vector3<f64> {
        let (sin, cos) = (self.turn_rate_rad_s * t).sin_cos();
        let v = self.velocity_ned_m_s;
        Vector3::new(v.x * cos - v.y * sin, v.x * sin + v.y * cos, v.z)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReleaseProblem {
    pub uav_position_ned_m: Vector3<f64>,
    /// The payload leaves with this velocity (paper: it inherits the UAV's).
    pub uav_velocity_ned_m_s: Vector3<f64>,
    pub target: Target,
    /// NED down coordinate of the flat ground.
    pub ground_down_m: f64,
    /// From the release command to the payload leaving the hook.
    pub latency_s: f64,
    /// Latest command time considered.
    pub horizon_s: f64,
    /// A release is only offered if its miss is within this radius.
    pub hit_radius_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReleaseSolution {
    /// When to send the release command, from now.
    pub command_in_s: f64,
    /// When the payload lands, from now: the command, the latency and the fall.
    pub impact_in_s: f64,
    pub release_point_ned_m: Vector3<f64>,
    pub impact: Impact,
    /// Where the target is when the payload lands (eq 2 at t_f).
    pub target_at_impact_ned_m: Vector3<f64>,
    /// Paper eq 3's objective: the horizontal distance between the two.
    pub miss_m: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReleaseError {
    #[error("no release within {horizon_s} s lands within {hit_radius_m} m: the best misses by {best_miss_m:.2} m (command in {best_command_in_s:.2} s)")]
    OutOfReach {
        horizon_s: f64,
        hit_radius_m: f64,
        best_miss_m: f64,
        best_command_in_s: f64,
    },
    #[error("invalid release problem: {0}")]
    Invalid(String),
    #[error(transparent)]
    Fall(#[from] FallError),
}

impl ReleaseProblem {
    /// The outcome of commanding the release `command_in_s` from now.
    pub fn outcome(
        &self,
        env: &Environment,
        command_in_s: f64,
    ) -> Result<ReleaseSolution, FallError> {
        let leaves_at = command_in_s + self.latency_s;
        let release = PayloadState {
            position_ned_m: self.uav_position_ned_m + self.uav_velocity_ned_m_s * leaves_at,
            velocity_ned_m_s: self.uav_velocity_ned_m_s,
        };
        let impact = impact(env, &release, self.ground_down_m)?;
        let impact_in_s = leaves_at + impact.fall_time_s;
        let target = self.target.at(impact_in_s);
        Ok(ReleaseSolution {
            command_in_s,
            impact_in_s,
            release_point_ned_m: release.position_ned_m,
            impact,
            target_at_impact_ned_m: target,
            miss_m: (impact.position_ned_m - target).xy().norm(),
        })
    }

    fn validate(&self) -> Result<(), ReleaseError> {
        let finite = [
            self.uav_position_ned_m,
            self.uav_velocity_ned_m_s,
            self.target.position_ned_m,
            self.target.velocity_ned_m_s,
        ]
        .iter()
        .flat_map(|v| v.iter())
        .chain([
            &self.target.turn_rate_rad_s,
            &self.ground_down_m,
            &self.latency_s,
            &self.horizon_s,
            &self.hit_radius_m,
        ])
        .all(|v| v.is_finite());
        if !finite {
            return Err(ReleaseError::Invalid("non-finite input".into()));
        }
        if self.latency_s < 0.0 || self.horizon_s < 0.0 || self.hit_radius_m <= 0.0 {
            return Err(ReleaseError::Invalid(format!(
                "need latency_s >= 0 ({}), horizon_s >= 0 ({}), hit_radius_m > 0 ({})",
                self.latency_s, self.horizon_s, self.hit_radius_m
            )));
        }
        Ok(())
    }
}

/// Samples over the horizon, then refines around the best sample.
const SAMPLES: usize = 400;

/// Paper eq 3: the command time in `[0, horizon_s]` that minimises the miss.
pub fn solve(env: &Environment, problem: &ReleaseProblem) -> Result<ReleaseSolution, ReleaseError> {
    problem.validate()?;
    let miss = |t: f64| problem.outcome(env, t).map(|s| s.miss_m);
    let step = problem.horizon_s / SAMPLES as f64;
    let mut best = (0.0, miss(0.0)?);
    for i in 1..=SAMPLES {
        let t = i as f64 * step;
        let m = miss(t)?;
        if m < best.1 {
            best = (t, m);
        }
    }
    // Golden-section search on the bracket around the best sample.
    let (mut a, mut b) = (
        (best.0 - step).max(0.0),
        (best.0 + step).min(problem.horizon_s),
    );
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - ratio * (b - a), a + ratio * (b - a));
    let (mut fc, mut fd) = (miss(c)?, miss(d)?);
    while b - a > 1e-9 {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - ratio * (b - a);
            fc = miss(c)?;
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + ratio * (b - a);
            fd = miss(d)?;
        }
    }
    let refined = problem.outcome(env, 0.5 * (a + b))?;
    let solution = if refined.miss_m <= best.1 {
        refined
    } else {
        problem.outcome(env, best.0)?
    };
    if solution.miss_m > problem.hit_radius_m {
        return Err(ReleaseError::OutOfReach {
            horizon_s: problem.horizon_s,
            hit_radius_m: problem.hit_radius_m,
            best_miss_m: solution.miss_m,
            best_command_in_s: solution.command_in_s,
        });
    }
    Ok(solution)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Drag;

    fn problem(target_x: f64, target_vx: f64, latency_s: f64) -> ReleaseProblem {
        ReleaseProblem {
            uav_position_ned_m: Vector3::new(0.0, 0.0, -20.0),
            uav_velocity_ned_m_s: Vector3::new(5.0, 0.0, 0.0),
            target: Target {
                position_ned_m: Vector3::new(target_x, 0.0, 0.0),
                velocity_ned_m_s: Vector3::new(target_vx, 0.0, 0.0),
                turn_rate_rad_s: 0.0,
            },
            ground_down_m: 0.0,
            latency_s,
            horizon_s: 20.0,
            hit_radius_m: 0.5,
        }
    }

    #[test]
    fn in_vacuum_a_still_target_is_hit_from_v_times_fall_time_before_it() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        let fall = (2.0 * 20.0 / env.gravity_m_s2).sqrt();
        let solution = solve(&env, &problem(40.0, 0.0, 0.0)).unwrap();
        // The payload leaves 5 * fall metres short of the target: at x = 40 - 5 fall.
        assert!((solution.release_point_ned_m.x - (40.0 - 5.0 * fall)).abs() < 1e-6);
        assert!((solution.command_in_s - (40.0 - 5.0 * fall) / 5.0).abs() < 1e-6);
        assert!(solution.miss_m < 1e-6);
    }

    #[test]
    fn a_turning_target_runs_along_its_circle_and_a_slight_turn_joins_the_straight_line() {
        // North at 2 m/s turning right at 0.1 rad/s: a 20 m circle centred 20 m east.
        let turning = Target {
            position_ned_m: Vector3::new(0.0, 0.0, 0.0),
            velocity_ned_m_s: Vector3::new(2.0, 0.0, 0.0),
            turn_rate_rad_s: 0.1,
        };
        for t in [0.5, 3.0, 5.0 * std::f64::consts::PI, 40.0] {
            let on_circle =
                Vector3::new(20.0 * (0.1 * t).sin(), 20.0 * (1.0 - (0.1 * t).cos()), 0.0);
            assert!(
                (turning.at(t) - on_circle).norm() < 1e-9,
                "t {t}: {}",
                turning.at(t)
            );
            let tangent = Vector3::new(2.0 * (0.1 * t).cos(), 2.0 * (0.1 * t).sin(), 0.0);
            assert!((turning.velocity_at(t) - tangent).norm() < 1e-12);
        }
        // Either side of the switch to the series, the arc's Taylor expansion to 1e-10 m; and
        // without a turn, eq 2 itself.
        let at = |w: f64| {
            Target {
                turn_rate_rad_s: w,
                ..turning
            }
            .at(1.0)
        };
        for w in [0.99e-4_f64, 1.01e-4] {
            let arc = Vector3::new(
                2.0 * (1.0 - w * w / 6.0),
                2.0 * (w / 2.0 - w.powi(3) / 24.0),
                0.0,
            );
            assert!((at(w) - arc).norm() < 1e-8, "{w}: {}", at(w) - arc);
        }
        assert_eq!(at(0.0), Vector3::new(2.0, 0.0, 0.0));
        let left = Target {
            turn_rate_rad_s: -0.1,
            ..turning
        }
        .at(3.0);
        assert!(
            (left.y + turning.at(3.0).y).abs() < 1e-12,
            "a left turn mirrors a right one"
        );
    }

    #[test]
    fn latency_moves_the_command_earlier_by_the_latency() {
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let prompt = solve(&env, &problem(40.0, 1.5, 0.0)).unwrap();
        let late = solve(&env, &problem(40.0, 1.5, 0.25)).unwrap();
        assert!((prompt.command_in_s - late.command_in_s - 0.25).abs() < 1e-6);
        assert!((prompt.release_point_ned_m - late.release_point_ned_m).norm() < 1e-5);
    }

    #[test]
    fn a_moving_target_is_led_as_the_closed_form_says() {
        // Vacuum, UAV at 5 m/s, target 40 m ahead at 2 m/s, latency 0.1 s: the payload lands at
        // 5 (c + 0.1) + 5 t_f and the target is at 40 + 2 (c + 0.1 + t_f), so
        // c = (39.7 - 3 t_f) / 3.
        let env = Environment::new(Drag::None, Vector3::zeros());
        let fall = (2.0 * 20.0 / env.gravity_m_s2).sqrt();
        let solution = solve(&env, &problem(40.0, 2.0, 0.1)).unwrap();
        assert!(
            (solution.command_in_s - (39.7 - 3.0 * fall) / 3.0).abs() < 1e-6,
            "{}",
            solution.command_in_s
        );
        assert!(solution.miss_m < 1e-6);
    }

    #[test]
    fn a_target_behind_the_uav_is_out_of_reach_and_the_error_says_by_how_much() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        let err = solve(&env, &problem(-30.0, 0.0, 0.0)).unwrap_err();
        let fall = (2.0 * 20.0 / env.gravity_m_s2).sqrt();
        match err {
            ReleaseError::OutOfReach {
                best_miss_m,
                best_command_in_s,
                ..
            } => {
                assert!((best_miss_m - (30.0 + 5.0 * fall)).abs() < 1e-6);
                assert_eq!(best_command_in_s, 0.0);
            }
            other => panic!("{other:?}"),
        }
    }
}
