//! Closed-loop runs on the tracking plane, as in the paper's 5.2: a target point moves on the
//! plane, a controller commands the servo every `dt`, and the run records what happened. The
//! metrics are the ones the design brief asks for: tracking error after convergence,
//! oscillation (rate sign changes), peak rate, and time near the singularity.

use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::{Controller, GimbalJoints, ServoModel, ServoState, TrackingInput, TrackingPlane};

/// A target moving on the plane: position and velocity at time t.
pub trait PlaneTrajectory {
    fn at(&self, t: f64) -> (Vector2<f64>, Vector2<f64>);
}

/// The paper's curved case: from the origin with `v = (2 cos 2t, 0.5)`.
pub struct PaperCurve;

impl PlaneTrajectory for PaperCurve {
    fn at(&self, t: f64) -> (Vector2<f64>, Vector2<f64>) {
        (
            Vector2::new((2.0 * t).sin(), 0.5 * t),
            Vector2::new(2.0 * (2.0 * t).cos(), 0.5),
        )
    }
}

/// A straight line at constant velocity.
pub struct Line {
    pub start_m: Vector2<f64>,
    pub velocity_m_s: Vector2<f64>,
}

impl PlaneTrajectory for Line {
    fn at(&self, t: f64) -> (Vector2<f64>, Vector2<f64>) {
        (self.start_m + self.velocity_m_s * t, self.velocity_m_s)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    pub time_s: f64,
    pub target_m: [f64; 2],
    pub gimbal_m: [f64; 2],
    pub yaw_rad: f64,
    pub tilt_rad: f64,
    pub yaw_rate_cmd_rad_s: f64,
    pub tilt_rate_cmd_rad_s: f64,
}

#[derive(Debug, Clone, Copy)]
pub struct RunSettings {
    pub dt_s: f64,
    pub duration_s: f64,
    /// The servo is integrated this many times per control step.
    pub substeps: u32,
    pub initial: GimbalJoints,
    pub seed: u64,
}

/// Runs `controller` against `trajectory` and returns one sample per control step.
pub fn run(
    plane: &TrackingPlane,
    controller: &mut dyn Controller,
    servo: &ServoModel,
    trajectory: &dyn PlaneTrajectory,
    settings: &RunSettings,
) -> Vec<Sample> {
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mut state = ServoState {
        angles: settings.initial,
        ..Default::default()
    };
    let steps = (settings.duration_s / settings.dt_s).round() as usize;
    let mut samples = Vec::with_capacity(steps);
    for step in 0..steps {
        let t = step as f64 * settings.dt_s;
        let (target, velocity) = trajectory.at(t);
        let input = TrackingInput {
            angles: servo.measure(&state, &mut rng),
            target_point_m: target,
            target_velocity_m_s: velocity,
            dt_s: settings.dt_s,
        };
        let command = controller.command(plane, &input);
        let gimbal = plane.point(state.angles);
        samples.push(Sample {
            time_s: t,
            target_m: [target.x, target.y],
            gimbal_m: [gimbal.x, gimbal.y],
            yaw_rad: state.angles.yaw_rad,
            tilt_rad: state.angles.tilt_rad,
            yaw_rate_cmd_rad_s: command.yaw_rad_s,
            tilt_rate_cmd_rad_s: command.tilt_rad_s,
        });
        let h = settings.dt_s / f64::from(settings.substeps);
        for _ in 0..settings.substeps {
            state = servo.step(&state, command, h);
        }
    }
    samples
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    pub rms_error_m: f64,
    pub max_error_m: f64,
    /// Sign changes of the commanded rates (both joints, beyond the deadband), per second,
    /// over the whole run: the start at nadir is where an undamped inverse chatters.
    pub sign_changes_per_s: f64,
    pub peak_rate_rad_s: f64,
    /// Time with |tilt| below `near_singularity_rad`.
    pub near_singularity_s: f64,
}

/// Commanded rates smaller than this do not count as a direction (noise around zero).
pub const RATE_DEADBAND_RAD_S: f64 = 0.01;
pub const NEAR_SINGULARITY_RAD: f64 = 0.05;

/// Tracking errors over the samples from `settle_s` on (after convergence); the rest over all.
pub fn metrics(samples: &[Sample], dt_s: f64, settle_s: f64) -> Metrics {
    let settled: Vec<&Sample> = samples.iter().filter(|s| s.time_s >= settle_s).collect();
    let error = |s: &Sample| {
        Vector2::new(s.target_m[0] - s.gimbal_m[0], s.target_m[1] - s.gimbal_m[1]).norm()
    };
    let n = settled.len().max(1) as f64;
    let sign = |v: f64| {
        if v > RATE_DEADBAND_RAD_S {
            1
        } else if v < -RATE_DEADBAND_RAD_S {
            -1
        } else {
            0
        }
    };
    let mut changes = 0usize;
    for joint in [
        |s: &Sample| s.yaw_rate_cmd_rad_s,
        |s: &Sample| s.tilt_rate_cmd_rad_s,
    ] {
        let signs: Vec<i32> = samples
            .iter()
            .map(|s| sign(joint(s)))
            .filter(|&s| s != 0)
            .collect();
        changes += signs.windows(2).filter(|w| w[0] != w[1]).count();
    }
    let span = samples.len() as f64 * dt_s;
    Metrics {
        rms_error_m: (settled.iter().map(|s| error(s).powi(2)).sum::<f64>() / n).sqrt(),
        max_error_m: settled.iter().map(|s| error(s)).fold(0.0, f64::max),
        sign_changes_per_s: if span > 0.0 {
            changes as f64 / span
        } else {
            0.0
        },
        peak_rate_rad_s: samples
            .iter()
            .map(|s| s.yaw_rate_cmd_rad_s.abs().max(s.tilt_rate_cmd_rad_s.abs()))
            .fold(0.0, f64::max),
        near_singularity_s: samples
            .iter()
            .filter(|s| s.tilt_rad.abs() < NEAR_SINGULARITY_RAD)
            .count() as f64
            * dt_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DampedJacobian;

    fn settings() -> RunSettings {
        RunSettings {
            dt_s: 0.05,
            duration_s: 20.0,
            substeps: 10,
            initial: GimbalJoints::default(),
            seed: 1,
        }
    }

    #[test]
    fn the_paper_curve_starts_at_the_origin_and_its_velocity_is_the_derivative() {
        let (p0, _) = PaperCurve.at(0.0);
        assert_eq!(p0, Vector2::zeros());
        let h = 1e-6;
        let numeric = (PaperCurve.at(1.3 + h).0 - PaperCurve.at(1.3 - h).0) / (2.0 * h);
        assert!((numeric - PaperCurve.at(1.3).1).norm() < 1e-8);
    }

    #[test]
    fn the_damped_controller_tracks_a_slow_line_closely_without_exceeding_the_rate_limit() {
        let plane = TrackingPlane { distance_m: 10.0 };
        let mut controller = DampedJacobian {
            kp_per_s: 2.0,
            max_speed_m_s: 5.0,
            damping_m: 0.5,
            max_rate_rad_s: 0.5,
        };
        let line = Line {
            start_m: Vector2::new(2.0, -3.0),
            velocity_m_s: Vector2::new(0.0, 0.3),
        };
        let samples = run(
            &plane,
            &mut controller,
            &ServoModel {
                min_tilt_rad: -1.5,
                ..Default::default()
            },
            &line,
            &settings(),
        );
        let m = metrics(&samples, 0.05, 5.0);
        assert!(m.rms_error_m < 0.05, "{m:?}");
        assert!(m.peak_rate_rad_s <= 0.5 + 1e-12);
    }

    #[test]
    fn sign_changes_are_counted_per_second_ignoring_the_deadband() {
        let sample = |t: f64, rate: f64| Sample {
            time_s: t,
            target_m: [0.0; 2],
            gimbal_m: [0.0; 2],
            yaw_rad: 0.0,
            tilt_rad: 1.0,
            yaw_rate_cmd_rad_s: rate,
            tilt_rate_cmd_rad_s: 0.0,
        };
        let rates = [0.1, -0.1, 0.001, -0.001, 0.1, 0.1, -0.2, 0.0];
        let samples: Vec<Sample> = rates
            .iter()
            .enumerate()
            .map(|(i, &r)| sample(i as f64 * 0.5, r))
            .collect();
        // Directions: + - (dead) (dead) + + - (dead): three changes over 4 s.
        let m = metrics(&samples, 0.5, 0.0);
        assert!((m.sign_changes_per_s - 3.0 / 4.0).abs() < 1e-12);
    }
}
