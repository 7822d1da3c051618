//! `eval gimbal`: the paper's 5.2 scenarios on the tracking plane for the damped Jacobian, the
//! undamped pseudo-inverse and PD angle tracking, with plots of the paths and the yaw rates.
//! The damped Jacobian is evaluated as the vehicle flies it (the gimbal service's defaults,
//! `PointingConfig`, which no shipped deploy overrides) and with the smaller lambda and V_max
//! this evaluation used before; the paper gives no values for either.

use std::fmt;
use std::path::Path;

use nalgebra::Vector2;
use serde::Serialize;
use trackdrop_control::scenario::{
    metrics, run as simulate, Line, Metrics, PaperCurve, PlaneTrajectory, RunSettings, Sample,
};
use trackdrop_control::{
    ControllerKind, DampedJacobian, GimbalJoints, PdAngle, ServoModel, TrackingPlane,
};

use trackdrop_pointing::PointingConfig;

use crate::plot::{create_folder, line_chart, Series};
use crate::LabError;

/// The paper does not state L; 10 m keeps its 5.2 trajectories (a few metres) at tilts up to
/// about 45 degrees.
const PLANE: TrackingPlane = TrackingPlane { distance_m: 10.0 };
/// Paper 5.2: control step and rate limit.
const DT_S: f64 = 0.05;
const MAX_RATE_RAD_S: f64 = 0.5;
const DURATION_S: f64 = 20.0;
/// Errors are measured after this, once the controllers have caught the target.
const SETTLE_S: f64 = 2.0;

fn controllers() -> Vec<(&'static str, ControllerKind)> {
    let damped = DampedJacobian {
        max_rate_rad_s: MAX_RATE_RAD_S,
        ..PointingConfig::default().controller
    };
    let tighter = DampedJacobian {
        max_speed_m_s: 5.0,
        damping_m: 0.5,
        ..damped
    };
    vec![
        ("damped-flown", ControllerKind::DampedJacobian(damped)),
        ("damped-l0.5-v5", ControllerKind::DampedJacobian(tighter)),
        (
            "pseudo-inverse",
            ControllerKind::DampedJacobian(damped.undamped()),
        ),
        (
            "pd-angle",
            ControllerKind::PdAngle(PdAngle {
                kp_per_s: 2.0,
                kd: 0.05,
                max_rate_rad_s: MAX_RATE_RAD_S,
                previous_error: None,
            }),
        ),
    ]
}

fn scenarios() -> Vec<(&'static str, Box<dyn PlaneTrajectory>)> {
    vec![
        ("curve", Box::new(PaperCurve)),
        (
            "line-through-nadir",
            Box::new(Line {
                start_m: Vector2::new(-5.0, -5.0),
                velocity_m_s: Vector2::new(0.5, 0.5),
            }),
        ),
        (
            "line-offset",
            Box::new(Line {
                start_m: Vector2::new(-5.0, 1.0),
                velocity_m_s: Vector2::new(0.5, 0.0),
            }),
        ),
    ]
}

/// A servo like the paper's: rate-commanded, 50 ms lag, 0.5 rad/s, tilt +-85 degrees, encoders
/// with 0.5 mrad noise and 0.1 mrad resolution.
fn servo() -> ServoModel {
    ServoModel {
        time_constant_s: 0.05,
        max_rate_rad_s: MAX_RATE_RAD_S,
        min_tilt_rad: -1.48,
        max_tilt_rad: 1.48,
        feedback_noise_rad: 5e-4,
        feedback_quantum_rad: 1e-4,
    }
}

/// One controller on one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct GimbalRow {
    pub scenario: &'static str,
    pub controller: &'static str,
    #[serde(flatten)]
    pub metrics: Metrics,
}

/// The report of `eval gimbal`: a row per scenario and controller, the plots in `plots`.
#[derive(Debug, Clone, Serialize)]
#[serde(transparent)]
pub struct GimbalReport {
    pub rows: Vec<GimbalRow>,
    #[serde(skip)]
    pub plots: std::path::PathBuf,
}

/// Runs every scenario with every controller and writes the plots into `out`.
pub fn evaluate(out: &Path) -> Result<GimbalReport, LabError> {
    create_folder(out)?;
    let settings = RunSettings {
        dt_s: DT_S,
        duration_s: DURATION_S,
        substeps: 10,
        initial: GimbalJoints::default(),
        seed: 1,
    };
    let mut rows = Vec::new();
    for (scenario, trajectory) in scenarios() {
        let mut runs: Vec<(&str, Vec<Sample>)> = Vec::new();
        for (name, mut controller) in controllers() {
            let samples = simulate(
                &PLANE,
                &mut controller,
                &servo(),
                trajectory.as_ref(),
                &settings,
            );
            rows.push(GimbalRow {
                scenario,
                controller: name,
                metrics: metrics(&samples, DT_S, SETTLE_S),
            });
            runs.push((name, samples));
        }
        let mut plane = vec![Series {
            dots: false,
            name: "target",
            points: runs[0]
                .1
                .iter()
                .map(|s| (s.target_m[0], s.target_m[1]))
                .collect(),
        }];
        plane.extend(runs.iter().map(|(name, samples)| {
            Series {
                dots: false,
                name,
                points: samples
                    .iter()
                    .map(|s| (s.gimbal_m[0], s.gimbal_m[1]))
                    .collect(),
            }
        }));
        line_chart(
            &out.join(format!("gimbal-{scenario}-plane.svg")),
            &format!("{scenario}: target and gimbal on the tracking plane (L = 10 m)"),
            ("forward m", "right m"),
            &plane,
            0,
            true,
        )?;
        let rates: Vec<Series> = runs
            .iter()
            .map(|(name, samples)| Series {
                dots: false,
                name,
                points: samples
                    .iter()
                    .map(|s| (s.time_s, s.yaw_rate_cmd_rad_s))
                    .collect(),
            })
            .collect();
        line_chart(
            &out.join(format!("gimbal-{scenario}-yaw-rate.svg")),
            &format!("{scenario}: commanded yaw rate"),
            ("time s", "rad/s"),
            &rates,
            1,
            false,
        )?;
    }
    Ok(GimbalReport {
        rows,
        plots: out.to_owned(),
    })
}

impl fmt::Display for GimbalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Paper 5.2 on the tracking plane: L = {} m, dt = {DT_S} s, w_max = {MAX_RATE_RAD_S} rad/s, {DURATION_S} s,",
            PLANE.distance_m
        )?;
        let flown = PointingConfig::default().controller;
        writeln!(
            f,
            "the damped Jacobian as flown: lambda = {} m, V_max = {} m/s, kp = {} /s;",
            flown.damping_m, flown.max_speed_m_s, flown.kp_per_s
        )?;
        writeln!(
            f,
            "gimbal starting at nadir; errors after {SETTLE_S} s. Plots in {}.\n",
            self.plots.display()
        )?;
        writeln!(
            f,
            "{:<20} {:<16} {:>9} {:>9} {:>13} {:>12} {:>13}",
            "scenario", "controller", "rms m", "max m", "sign ch./s", "peak rad/s", "near nadir s"
        )?;
        for r in &self.rows {
            let m = &r.metrics;
            writeln!(
                f,
                "{:<20} {:<16} {:>9.3} {:>9.3} {:>13.2} {:>12.3} {:>13.2}",
                r.scenario,
                r.controller,
                m.rms_error_m,
                m.max_error_m,
                m.sign_changes_per_s,
                m.peak_rate_rad_s,
                m.near_singularity_s
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_damped_jacobian_tracks_through_nadir_without_the_pseudo_inverses_chatter() {
        let out = tempfile::tempdir().unwrap();
        let report = evaluate(out.path()).unwrap();
        assert_eq!(report.rows.len(), 12);
        let row = |scenario, controller| {
            &report
                .rows
                .iter()
                .find(|r| r.scenario == scenario && r.controller == controller)
                .unwrap()
                .metrics
        };
        let (damped, undamped) = (
            row("line-through-nadir", "damped-flown"),
            row("line-through-nadir", "pseudo-inverse"),
        );
        // Paper 5.2: through the singularity the damping keeps the error down and the rate
        // commands from flipping sign.
        assert!(
            damped.rms_error_m < 0.5 * undamped.rms_error_m,
            "{damped:?} {undamped:?}"
        );
        assert!(
            damped.sign_changes_per_s < 0.5 * undamped.sign_changes_per_s,
            "{damped:?} {undamped:?}"
        );
        for scenario in ["curve", "line-through-nadir", "line-offset"] {
            for name in ["plane", "yaw-rate"] {
                let plot = out.path().join(format!("gimbal-{scenario}-{name}.svg"));
                assert!(std::fs::read_to_string(&plot).unwrap().contains("<svg"));
            }
        }
    }
}
