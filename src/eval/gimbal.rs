use std::path::Path;

use nalgebra::Vector2;
use serde::Serialize;
use trackdrop_control::scenario::{
    metrics, run as simulate, Line, Metrics, PaperCurve, PlaneTrajectory, RunSettings, Sample,
};
use trackdrop_control::{
    ControllerKind, DampedJacobian, GimbalJoints, PdAngle, ServoModel, TrackingPlane,
};

use super::plot::{line_chart, Series};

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
        kp_per_s: 2.0,
        max_speed_m_s: 5.0,
        damping_m: 0.5,
        max_rate_rad_s: MAX_RATE_RAD_S,
    };
    vec![
        ("damped-jacobian", ControllerKind::DampedJacobian(damped)),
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

#[derive(Serialize)]
struct Row {
    scenario: &'static str,
    controller: &'static str,
    #[serde(flatten)]
    metrics: Metrics,
}

pub fn run(out: &Path, json: bool) -> anyhow::Result<()> {
    std::fs::create_dir_all(out)?;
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
            rows.push(Row {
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
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!("Paper 5.2 on the tracking plane: L = {} m, dt = {DT_S} s, w_max = {MAX_RATE_RAD_S} rad/s, {DURATION_S} s,", PLANE.distance_m);
    println!(
        "gimbal starting at nadir; errors after {SETTLE_S} s. Plots in {}.\n",
        out.display()
    );
    println!(
        "{:<20} {:<16} {:>9} {:>9} {:>13} {:>12} {:>13}",
        "scenario", "controller", "rms m", "max m", "sign ch./s", "peak rad/s", "near nadir s"
    );
    for r in &rows {
        let m = &r.metrics;
        println!(
            "{:<20} {:<16} {:>9.3} {:>9.3} {:>13.2} {:>12.3} {:>13.2}",
            r.scenario,
            r.controller,
            m.rms_error_m,
            m.max_error_m,
            m.sign_changes_per_s,
            m.peak_rate_rad_s,
            m.near_singularity_s
        );
    }
    Ok(())
}
