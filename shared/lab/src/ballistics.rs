//! `eval ballistics`: the time of fall and drift over heights and speeds, the closed form
//! against RK4, and what each error source at release does to the miss (paper eq 3).

use std::fmt;

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;
use trackdrop_ballistics::dispersion::{dispersion, Dispersion, Uncertainty};
use trackdrop_ballistics::fall::impact;
use trackdrop_ballistics::integrate::rk4_until_ground;
use trackdrop_ballistics::release::{solve, ReleaseProblem, ReleaseSolution, Target};
use trackdrop_ballistics::{Drag, Environment, PayloadState};

use crate::LabError;

/// A sandbag-like payload: terminal velocity g/k = 98 m/s with linear drag.
const K_PER_S: f64 = 0.1;
/// Quadratic drag with a terminal velocity of sqrt(g/c) = 31 m/s, for comparison.
const C_PER_M: f64 = 0.01;

/// One release height and speed: the fall in closed form, and how far RK4 lands from it.
#[derive(Debug, Clone, Serialize)]
pub struct FallRow {
    pub height_m: f64,
    pub speed_m_s: f64,
    pub fall_time_s: f64,
    pub drift_m: f64,
    pub impact_speed_m_s: f64,
    pub closed_vs_rk4_mm: f64,
    pub quadratic_drift_m: f64,
}

/// The miss of the nominal plan when the truth has one error the plan did not know.
#[derive(Debug, Clone, Serialize)]
pub struct SensitivityRow {
    pub source: &'static str,
    pub error: &'static str,
    pub miss_m: f64,
}

/// The report of `eval ballistics`.
#[derive(Debug, Clone, Serialize)]
pub struct BallisticsReport {
    pub fall: Vec<FallRow>,
    /// The nominal case's plan, which every sensitivity row flies.
    #[serde(skip)]
    pub plan: ReleaseSolution,
    pub sensitivity: Vec<SensitivityRow>,
    /// Every error source at once as independent 1-sigma errors.
    pub dispersion: Dispersion,
}

fn fall_rows() -> Result<Vec<FallRow>, LabError> {
    let linear = Environment::new(Drag::Linear { k_per_s: K_PER_S }, Vector3::zeros());
    let quadratic = Environment::new(Drag::Quadratic { c_per_m: C_PER_M }, Vector3::zeros());
    let mut rows = Vec::new();
    for height_m in [10.0, 20.0, 40.0, 60.0, 80.0] {
        for speed_m_s in [0.0, 2.0, 5.0, 10.0] {
            let release = PayloadState {
                position_ned_m: Vector3::new(0.0, 0.0, -height_m),
                velocity_ned_m_s: Vector3::new(speed_m_s, 0.0, 0.0),
            };
            let closed = impact(&linear, &release, 0.0)?;
            let numeric = rk4_until_ground(&linear, &release, 0.0, 1e-3, 60.0)
                .ok_or(LabError::Rk4 { height_m })?;
            rows.push(FallRow {
                height_m,
                speed_m_s,
                fall_time_s: closed.fall_time_s,
                drift_m: closed.position_ned_m.x,
                impact_speed_m_s: closed.velocity_ned_m_s.norm(),
                closed_vs_rk4_mm: (closed.position_ned_m - numeric.state.position_ned_m).norm()
                    * 1e3,
                quadratic_drift_m: impact(&quadratic, &release, 0.0)?.position_ned_m.x,
            });
        }
    }
    Ok(rows)
}

/// The planned release of the nominal case (paper 5.3: 20 m, a target at constant velocity).
fn nominal() -> ReleaseProblem {
    ReleaseProblem {
        uav_position_ned_m: Vector3::new(0.0, 0.0, -20.0),
        uav_velocity_ned_m_s: Vector3::new(5.0, 0.0, 0.0),
        target: Target {
            position_ned_m: Vector3::new(6.0, 0.0, 0.0),
            velocity_ned_m_s: Vector3::new(3.0, 0.0, 0.0),
            turn_rate_rad_s: 0.0,
        },
        ground_down_m: 0.0,
        latency_s: 0.1,
        horizon_s: 10.0,
        hit_radius_m: 0.5,
    }
}

fn sensitivity_rows(
    env: &Environment,
    plan: &ReleaseSolution,
) -> Result<(Vec<SensitivityRow>, Dispersion), LabError> {
    let miss_when = |truth: ReleaseProblem, world: Environment| -> Result<f64, LabError> {
        Ok(truth.outcome(&world, plan.command_in_s)?.miss_m)
    };
    let mut rows = Vec::new();
    let mut row = |source, error, miss_m| {
        rows.push(SensitivityRow {
            source,
            error,
            miss_m,
        })
    };
    let base = nominal();
    let with = |change: &dyn Fn(&mut ReleaseProblem)| {
        let mut p = base;
        change(&mut p);
        p
    };
    row("none (the plan)", "-", miss_when(base, *env)?);
    row(
        "target position",
        "0.3 m along track",
        miss_when(with(&|p| p.target.position_ned_m.x += 0.3), *env)?,
    );
    row(
        "target velocity",
        "0.3 m/s along track",
        miss_when(with(&|p| p.target.velocity_ned_m_s.x += 0.3), *env)?,
    );
    row(
        "UAV velocity",
        "0.2 m/s along track",
        miss_when(with(&|p| p.uav_velocity_ned_m_s.x += 0.2), *env)?,
    );
    row(
        "height",
        "1 m lower than believed",
        miss_when(with(&|p| p.uav_position_ned_m.z += 1.0), *env)?,
    );
    let drag = Environment {
        drag: Drag::Linear {
            k_per_s: K_PER_S * 1.2,
        },
        ..*env
    };
    row("drag", "k 20% higher", miss_when(base, drag)?);
    let wind = Environment {
        wind_ned_m_s: Vector3::new(1.0, 0.0, 0.0),
        ..*env
    };
    row("wind", "1 m/s tail wind", miss_when(base, wind)?);
    row(
        "release latency",
        "20 ms longer",
        miss_when(with(&|p| p.latency_s += 0.02), *env)?,
    );
    let all = Uncertainty {
        target_position_cov_m2: Matrix3::from_diagonal(&Vector3::new(0.09, 0.09, 0.0)),
        target_velocity_cov_m2_s2: Matrix3::from_diagonal(&Vector3::new(0.09, 0.09, 0.0)),
        uav_velocity_sigma_m_s: 0.2,
        height_sigma_m: 1.0,
        drag_sigma_fraction: 0.2,
        wind_sigma_m_s: 1.0,
        latency_sigma_s: 0.02,
        ..Uncertainty::default()
    };
    let scatter = dispersion(env, &base, plan.command_in_s, &all, 5000, 1)?;
    Ok((rows, scatter))
}

/// Runs the whole evaluation.
pub fn evaluate() -> Result<BallisticsReport, LabError> {
    let env = Environment::new(Drag::Linear { k_per_s: K_PER_S }, Vector3::zeros());
    let plan = solve(&env, &nominal())?;
    let (sensitivity, dispersion) = sensitivity_rows(&env, &plan)?;
    Ok(BallisticsReport {
        fall: fall_rows()?,
        plan,
        sensitivity,
        dispersion,
    })
}

impl fmt::Display for BallisticsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Time of fall and drift, linear drag k = {K_PER_S} 1/s (closed form), vs RK4 (1 ms steps),"
        )?;
        writeln!(
            f,
            "and the drift with quadratic drag c = {C_PER_M} 1/m. Release level, no wind.\n"
        )?;
        writeln!(
            f,
            "{:>8} {:>8} {:>9} {:>9} {:>12} {:>14} {:>14}",
            "height m", "speed", "t_f s", "drift m", "impact m/s", "|cf-rk4| mm", "quad drift m"
        )?;
        for r in &self.fall {
            writeln!(
                f,
                "{:>8.0} {:>8.1} {:>9.3} {:>9.3} {:>12.2} {:>14.2e} {:>14.3}",
                r.height_m,
                r.speed_m_s,
                r.fall_time_s,
                r.drift_m,
                r.impact_speed_m_s,
                r.closed_vs_rk4_mm,
                r.quadratic_drift_m
            )?;
        }
        let plan = &self.plan;
        writeln!(
            f,
            "\nSensitivity of the miss (paper eq 3) at 20 m, UAV 5 m/s, target 3 m/s along track from 6 m ahead,\nlatency 100 ms: the plan commands the release in {:.3} s, at x = {:.2} m, to land at x = {:.2} m\nafter {:.3} s of fall (predicted miss {:.1e} m). Each row gives the truth one error the plan did not know.\n",
            plan.command_in_s,
            plan.release_point_ned_m.x,
            plan.impact.position_ned_m.x,
            plan.impact.fall_time_s,
            plan.miss_m
        )?;
        writeln!(f, "{:<18} {:<24} {:>8}", "error source", "error", "miss m")?;
        for r in &self.sensitivity {
            writeln!(f, "{:<18} {:<24} {:>8.3}", r.source, r.error, r.miss_m)?;
        }
        let d = &self.dispersion;
        writeln!(
            f,
            "\nAll of them at once as independent 1-sigma errors (Monte Carlo, {} samples): CEP50 {:.2} m, R95 {:.2} m.",
            d.samples, d.cep50_m, d.r95_m
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_closed_form_and_rk4_agree_and_a_level_release_at_rest_has_no_drift() {
        let report = evaluate().unwrap();
        assert_eq!(report.fall.len(), 20);
        for r in &report.fall {
            assert!(r.closed_vs_rk4_mm < 1.0, "{r:?}");
            // Linear drag: a fall takes longer than in vacuum, sqrt(2h/g).
            assert!(r.fall_time_s > (2.0 * r.height_m / 9.80665).sqrt(), "{r:?}");
            // Linear drag decays the horizontal speed as e^(-kt): x = v0 / k (1 - e^(-k t_f)).
            let drift = r.speed_m_s / K_PER_S * (1.0 - (-K_PER_S * r.fall_time_s).exp());
            assert!((r.drift_m - drift).abs() < 1e-9, "{r:?}");
        }
    }

    #[test]
    fn the_plan_hits_and_each_unknown_error_misses() {
        let report = evaluate().unwrap();
        let (planned, errors) = report.sensitivity.split_first().unwrap();
        assert!(planned.miss_m < 0.05, "{planned:?}");
        for r in errors {
            assert!(r.miss_m > planned.miss_m, "{r:?}");
        }
        // A target 0.3 m further along is missed by 0.3 m: the plan does not move.
        let position = &report.sensitivity[1];
        assert!((position.miss_m - 0.3).abs() < 0.05, "{position:?}");
        assert!(report.dispersion.cep50_m < report.dispersion.r95_m);
        assert!(report.to_string().contains("CEP50"));
    }
}
