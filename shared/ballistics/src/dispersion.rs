//! How far the impacts of a planned release scatter around the target, given what is uncertain
//! at release time (ours; the paper reports one drop). A Monte Carlo over the error sources with
//! a fixed seed, so that a plan and its figures are reproducible.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::release::ReleaseProblem;
use crate::Environment;

/// One-sigma uncertainties of the inputs of a release, all independent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Uncertainty {
    /// Of the target's fused position (the track's covariance), m^2.
    pub target_position_cov_m2: Matrix3<f64>,
    /// Of the target's fused velocity, (m/s)^2.
    pub target_velocity_cov_m2_s2: Matrix3<f64>,
    /// Of an acceleration the target's straight-line prediction leaves out, (m/s^2)^2: its
    /// position at impact is then off by `a t^2 / 2`, `t` from now to the impact.
    #[serde(default)]
    pub target_acceleration_cov_m2_s4: Matrix3<f64>,
    /// Of the target's turn rate (see `Target::turn_rate_rad_s`), rad/s.
    #[serde(default)]
    pub target_turn_rate_sigma_rad_s: f64,
    /// What the turn rate's error does to the target's position and velocity now, per rad/s
    /// (drawn with the same error as the rate): a rate fitted from past samples carried them
    /// along its turn to now.
    #[serde(default)]
    pub target_turn_lever: Lever,
    /// What the height's error does to them, per metre the UAV is higher than it is taken to
    /// be: the target was located by intersecting lines of sight with the ground from that
    /// height, so it is further off along them, and moves as they turn (drawn with the same
    /// error as the height).
    #[serde(default)]
    pub target_height_lever: Lever,
    /// Per horizontal axis, of the UAV's velocity (GPS), m/s.
    pub uav_velocity_sigma_m_s: f64,
    /// Of the UAV's height above the ground (barometer), m.
    pub height_sigma_m: f64,
    /// Relative, of the drag coefficient.
    pub drag_sigma_fraction: f64,
    /// Per horizontal axis, of the wind, m/s.
    pub wind_sigma_m_s: f64,
    /// Of the release mechanism's latency, s.
    pub latency_sigma_s: f64,
}

impl Default for Uncertainty {
    fn default() -> Self {
        Self {
            target_position_cov_m2: Matrix3::zeros(),
            target_velocity_cov_m2_s2: Matrix3::zeros(),
            target_acceleration_cov_m2_s4: Matrix3::zeros(),
            target_turn_rate_sigma_rad_s: 0.0,
            target_turn_lever: Lever::default(),
            target_height_lever: Lever::default(),
            uav_velocity_sigma_m_s: 0.0,
            height_sigma_m: 0.0,
            drag_sigma_fraction: 0.0,
            wind_sigma_m_s: 0.0,
            latency_sigma_s: 0.0,
        }
    }
}

/// How far the target's position and velocity now move per unit of another input's error.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lever {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
}

impl Lever {
    fn apply(&self, target: &mut crate::release::Target, error: f64) {
        target.position_ned_m += self.position_ned_m * error;
        target.velocity_ned_m_s += self.velocity_ned_m_s * error;
    }
}

/// Radial miss statistics in the ground plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Dispersion {
    /// Half of the impacts land within this radius of the target.
    pub cep50_m: f64,
    /// 95% land within this radius.
    pub r95_m: f64,
    /// Mean impact offset from the target, NED (a bias in the plan or the model).
    pub mean_offset_ned_m: Vector3<f64>,
    pub samples: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DispersionError {
    #[error("covariance of the {0} is not positive semi-definite")]
    Covariance(&'static str),
    #[error("need at least 10 samples, got {0}")]
    TooFewSamples(usize),
}

/// Square root of a covariance for sampling: Cholesky, after adding a jitter relative to its
/// size so that a semi-definite matrix (a zero row, perfectly correlated axes) passes.
fn sqrt_cov(cov: &Matrix3<f64>, what: &'static str) -> Result<Matrix3<f64>, DispersionError> {
    if cov.iter().any(|v| !v.is_finite()) {
        return Err(DispersionError::Covariance(what));
    }
    let jittered = cov + Matrix3::identity() * (1e-12 * cov.trace().abs()).max(1e-30);
    jittered
        .cholesky()
        .map(|c| c.l())
        .ok_or(DispersionError::Covariance(what))
}

/// Scatter of the impacts when the release is commanded at `command_in_s`, as planned from
/// `problem` (the estimates), while the truth differs from the estimates by `uncertainty`.
pub fn dispersion(
    env: &Environment,
    problem: &ReleaseProblem,
    command_in_s: f64,
    uncertainty: &Uncertainty,
    samples: usize,
    seed: u64,
) -> Result<Dispersion, DispersionError> {
    if samples < 10 {
        return Err(DispersionError::TooFewSamples(samples));
    }
    let position_sqrt = sqrt_cov(&uncertainty.target_position_cov_m2, "target position")?;
    let velocity_sqrt = sqrt_cov(&uncertainty.target_velocity_cov_m2_s2, "target velocity")?;
    let acceleration_sqrt = sqrt_cov(
        &uncertainty.target_acceleration_cov_m2_s4,
        "target acceleration",
    )?;
    // The acceleration and the turn rate draw from streams of their own, so that without them
    // the other sources' draws, and so the figures, are what they were before they were
    // modelled.
    let mut acceleration_rng = ChaCha8Rng::seed_from_u64(seed);
    acceleration_rng.set_stream(1);
    let mut turn_rng = ChaCha8Rng::seed_from_u64(seed);
    turn_rng.set_stream(2);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    let mut offsets = Vec::with_capacity(samples);
    for _ in 0..samples {
        let mut truth = *problem;
        let mut world = *env;
        let mut n3 = || Vector3::new(normal(), normal(), normal());
        truth.target.position_ned_m += position_sqrt * n3();
        truth.target.velocity_ned_m_s += velocity_sqrt * n3();
        let turn: f64 = StandardNormal.sample(&mut turn_rng);
        let turn = turn * uncertainty.target_turn_rate_sigma_rad_s;
        truth.target.turn_rate_rad_s += turn;
        uncertainty.target_turn_lever.apply(&mut truth.target, turn);
        let horizontal = |sigma: f64, n: Vector3<f64>| Vector3::new(n.x, n.y, 0.0) * sigma;
        truth.uav_velocity_ned_m_s += horizontal(uncertainty.uav_velocity_sigma_m_s, n3());
        world.wind_ned_m_s += horizontal(uncertainty.wind_sigma_m_s, n3());
        let n = n3();
        truth.uav_position_ned_m.z += n.x * uncertainty.height_sigma_m;
        uncertainty
            .target_height_lever
            .apply(&mut truth.target, -n.x * uncertainty.height_sigma_m);
        truth.latency_s = (truth.latency_s + n.y * uncertainty.latency_sigma_s).max(0.0);
        world.drag = world
            .drag
            .scaled((1.0 + n.z * uncertainty.drag_sigma_fraction).max(0.0));
        // A sample whose release would not fall (height error past the ground) is a miss as
        // large as the release altitude: it counts against the plan, never silently vanishes.
        offsets.push(match truth.outcome(&world, command_in_s) {
            Ok(outcome) => {
                let a = acceleration_sqrt
                    * Vector3::from_fn(|_, _| StandardNormal.sample(&mut acceleration_rng));
                let t = outcome.impact_in_s;
                let target = outcome.target_at_impact_ned_m + a * (0.5 * t * t);
                Ok((outcome.impact.position_ned_m - target).xy())
            }
            Err(_) => Err(problem.ground_down_m - problem.uav_position_ned_m.z),
        });
    }
    let shift = noise_in_the_offset(&offsets);
    let mut offset_sum = Vector2::zeros();
    let misses = offsets
        .iter()
        .map(|o| match o {
            Ok(offset) => {
                let offset = offset - shift;
                offset_sum += offset;
                offset.norm()
            }
            Err(miss) => *miss,
        })
        .collect();
    let mean = offset_sum / samples as f64;
    Ok(Dispersion::from_misses(
        misses,
        Vector3::new(mean.x, mean.y, 0.0),
    ))
}

/// The part of the samples' mean offset that is the noise of the estimates it was planned
/// from. The plan's own offset (where it believes the payload lands, from the target) is
/// computed from the same estimates whose errors the samples draw, so an offset within that
/// noise is mostly the noise: counted as a bias and again as the spread, it is counted twice.
/// By moments, as the target fit debiases its acceleration: the squared Mahalanobis length
/// of a mean `m` under the samples' covariance is expected at `theta' S^-1 theta + 2`, so the
/// bias kept is `m sqrt(1 - 2 / d^2)`, none when the offset is within its noise.
fn noise_in_the_offset(offsets: &[Result<Vector2<f64>, f64>]) -> Vector2<f64> {
    let landed: Vec<Vector2<f64>> = offsets.iter().filter_map(|o| o.ok()).collect();
    if landed.len() < 3 {
        return Vector2::zeros();
    }
    let n = landed.len() as f64;
    let mean = landed.iter().sum::<Vector2<f64>>() / n;
    let cov = landed
        .iter()
        .map(|o| (o - mean) * (o - mean).transpose())
        .sum::<Matrix2<f64>>()
        / (n - 1.0);
    let Some(d2) = cov
        .try_inverse()
        .map(|inverse| (mean.transpose() * inverse * mean)[0])
        .filter(|d2| d2.is_finite() && *d2 > 0.0)
    else {
        return Vector2::zeros();
    };
    mean * (1.0 - (1.0 - 2.0 / d2).max(0.0).sqrt())
}

impl Dispersion {
    /// The statistics of radial misses (at least one), and their mean offset.
    pub fn from_misses(mut misses: Vec<f64>, mean_offset_ned_m: Vector3<f64>) -> Self {
        misses.sort_by(f64::total_cmp);
        let samples = misses.len();
        let quantile =
            |q: f64| misses[((q * (samples - 1) as f64).round() as usize).min(samples - 1)];
        Dispersion {
            cep50_m: quantile(0.5),
            r95_m: quantile(0.95),
            mean_offset_ned_m,
            samples,
        }
    }
}

/// Impacts as `sim --runs` and `eval drops` report them: their dispersion and the worst miss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    #[serde(flatten)]
    pub dispersion: Dispersion,
    pub max_m: f64,
}

impl Spread {
    /// The spread of `(radial miss, offset from the target in NED)` impacts; `None` without any.
    pub fn of(impacts: &[(f64, Vector3<f64>)]) -> Option<Self> {
        if impacts.is_empty() {
            return None;
        }
        let misses: Vec<f64> = impacts.iter().map(|(miss, _)| *miss).collect();
        let max_m = misses.iter().copied().fold(0.0, f64::max);
        let mean = impacts
            .iter()
            .map(|(_, offset)| offset)
            .sum::<Vector3<f64>>()
            / impacts.len() as f64;
        Some(Self {
            dispersion: Dispersion::from_misses(misses, mean),
            max_m,
        })
    }
}

impl std::fmt::Display for Spread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let d = &self.dispersion;
        writeln!(f, "CEP50             {:.3} m", d.cep50_m)?;
        writeln!(f, "R95               {:.3} m", d.r95_m)?;
        writeln!(f, "max               {:.3} m", self.max_m)?;
        writeln!(
            f,
            "mean offset       ({:.3}, {:.3}) m north, east",
            d.mean_offset_ned_m.x, d.mean_offset_ned_m.y
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::release::{solve, Target};
    use crate::Drag;

    fn problem() -> ReleaseProblem {
        ReleaseProblem {
            uav_position_ned_m: Vector3::new(0.0, 0.0, -20.0),
            uav_velocity_ned_m_s: Vector3::new(5.0, 0.0, 0.0),
            target: Target {
                position_ned_m: Vector3::new(40.0, 0.0, 0.0),
                velocity_ned_m_s: Vector3::new(2.0, 0.0, 0.0),
                turn_rate_rad_s: 0.0,
            },
            ground_down_m: 0.0,
            latency_s: 0.1,
            horizon_s: 20.0,
            hit_radius_m: 0.5,
        }
    }

    #[test]
    fn isotropic_target_position_error_gives_the_rayleigh_radii() {
        // A circular normal error of sigma per axis: radial miss is Rayleigh, with median
        // sigma sqrt(2 ln 2) and 95th percentile sigma sqrt(-2 ln 0.05).
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let plan = solve(&env, &problem()).unwrap();
        let sigma = 0.3;
        let uncertainty = Uncertainty {
            target_position_cov_m2: Matrix3::from_diagonal(&Vector3::new(
                sigma * sigma,
                sigma * sigma,
                0.0,
            )),
            ..Default::default()
        };
        let d = dispersion(&env, &problem(), plan.command_in_s, &uncertainty, 20_000, 7).unwrap();
        let cep = sigma * (2.0 * 2f64.ln()).sqrt();
        let r95 = sigma * (-2.0 * 0.05f64.ln()).sqrt();
        assert!(
            (d.cep50_m - cep).abs() / cep < 0.03,
            "{} vs {cep}",
            d.cep50_m
        );
        assert!((d.r95_m - r95).abs() / r95 < 0.03, "{} vs {r95}", d.r95_m);
        assert!(d.mean_offset_ned_m.norm() < 0.01);
    }

    /// The problem's plan scattered by `uncertainty` alone (20,000 draws), in `env`, and the
    /// time from now to its impact.
    fn scattered(env: &Environment, uncertainty: &Uncertainty) -> (Dispersion, f64) {
        let plan = solve(env, &problem()).unwrap();
        let d = dispersion(env, &problem(), plan.command_in_s, uncertainty, 20_000, 7).unwrap();
        (d, plan.impact_in_s)
    }

    /// A one-dimensional error of `sigma_m` at the impact gives a half-normal miss: its
    /// median, which the dispersion's CEP50 must be.
    fn assert_half_normal(d: &Dispersion, sigma_m: f64) -> f64 {
        let cep = 0.6745 * sigma_m;
        assert!(
            (d.cep50_m - cep).abs() / cep < 0.03,
            "{} vs {cep}",
            d.cep50_m
        );
        cep
    }

    #[test]
    fn an_unmodelled_acceleration_scatters_the_target_by_half_a_t_squared() {
        // An acceleration of sigma along east alone: the target is off by a t^2 / 2 at the
        // impact, t from now.
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let sigma = 0.5;
        let uncertainty = Uncertainty {
            target_acceleration_cov_m2_s4: Matrix3::from_diagonal(&Vector3::new(
                0.0,
                sigma * sigma,
                0.0,
            )),
            ..Default::default()
        };
        let (d, t) = scattered(&env, &uncertainty);
        let cep = assert_half_normal(&d, sigma * t * t / 2.0);
        // Either way along east: no bias.
        assert!(
            d.mean_offset_ned_m.norm() < 0.02 * cep,
            "{}",
            d.mean_offset_ned_m
        );
    }

    #[test]
    fn an_uncertain_turn_rate_scatters_the_target_across_its_track() {
        // The problem's target runs north at 2 m/s: a turn rate off by w puts it w v t^2 / 2
        // east or west at the impact (to first order in w t).
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let sigma = 0.02;
        let uncertainty = Uncertainty {
            target_turn_rate_sigma_rad_s: sigma,
            ..Default::default()
        };
        let (d, t) = scattered(&env, &uncertainty);
        let cep = assert_half_normal(&d, sigma * 2.0 * t * t / 2.0);
        assert!(d.mean_offset_ned_m.y.abs() < 0.02 * cep);
    }

    #[test]
    fn a_turn_rates_lever_moves_the_target_with_the_same_error_as_its_rate() {
        // The same target, its position and velocity now moved east by 1.5 m and 3 m/s per
        // rad/s of the rate's error: at the impact that error w puts it
        // w (1.5 + 3 t + v t^2 / 2) east, the three together (drawn apart, they would add in
        // quadrature, a third less here).
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let sigma = 0.02;
        let uncertainty = Uncertainty {
            target_turn_rate_sigma_rad_s: sigma,
            target_turn_lever: Lever {
                position_ned_m: Vector3::new(0.0, 1.5, 0.0),
                velocity_ned_m_s: Vector3::new(0.0, 3.0, 0.0),
            },
            ..Default::default()
        };
        let (d, t) = scattered(&env, &uncertainty);
        assert_half_normal(&d, sigma * (1.5 + 3.0 * t + 2.0 * t * t / 2.0));
    }

    #[test]
    fn a_height_error_that_moves_the_located_target_as_it_moves_the_impact_cancels() {
        // In vacuum, a UAV at 5 m/s a metre higher than it is taken to be throws the payload
        // 5 dt_f/dh = 5 / (g t_f) m further along north, where the 2 m/s target is
        // 2 / (g t_f) m further on: 3 / (g t_f) m from it. A target located from that height
        // and moved as far the same way (its lever) cancels it to first order.
        let env = Environment::new(Drag::None, Vector3::zeros());
        let fall_s = solve(&env, &problem()).unwrap().impact.fall_time_s;
        let sigma = 0.5;
        let along_per_m = 3.0 / (crate::STANDARD_GRAVITY_M_S2 * fall_s);
        let unlevered = Uncertainty {
            height_sigma_m: sigma,
            ..Default::default()
        };
        let levered = Uncertainty {
            target_height_lever: Lever {
                position_ned_m: Vector3::new(along_per_m, 0.0, 0.0),
                velocity_ned_m_s: Vector3::zeros(),
            },
            ..unlevered
        };
        assert_half_normal(&scattered(&env, &unlevered).0, sigma * along_per_m);
        let levered = scattered(&env, &levered).0.cep50_m;
        assert!(levered < 0.05 * 0.6745 * sigma * along_per_m, "{levered}");
    }

    /// The dispersion of a plan whose impact lands `offset_m` east of the target, with a
    /// circular target position error of `sigma_m`.
    fn offset_plan(offset_m: f64, sigma_m: f64) -> Dispersion {
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let plan = solve(&env, &problem()).unwrap();
        let mut offset = problem();
        offset.target.position_ned_m.y -= offset_m;
        let uncertainty = Uncertainty {
            target_position_cov_m2: Matrix3::from_diagonal(&Vector3::new(
                sigma_m * sigma_m,
                sigma_m * sigma_m,
                0.0,
            )),
            ..Default::default()
        };
        dispersion(&env, &offset, plan.command_in_s, &uncertainty, 4000, 3).unwrap()
    }

    #[test]
    fn a_planned_offset_beyond_its_noise_is_a_bias_and_one_within_it_is_the_noise() {
        // 0.8 m against 0.05 m of noise: d^2 = 256, kept at sqrt(1 - 2/256) of itself.
        let far = offset_plan(0.8, 0.05);
        assert!((far.mean_offset_ned_m.y - 0.8 * (1.0 - 2.0 / 256.0f64).sqrt()).abs() < 0.01);
        assert!((far.cep50_m - 0.8).abs() < 0.02, "{}", far.cep50_m);
        // 0.3 m against 0.5 m: d^2 = 0.36, under the 2 that noise alone gives; the scatter
        // is the noise's, Rayleigh around the target.
        let within = offset_plan(0.3, 0.5);
        assert!(within.mean_offset_ned_m.norm() < 1e-9);
        let rayleigh = 0.5 * (2.0 * 2f64.ln()).sqrt();
        assert!(
            (within.cep50_m - rayleigh).abs() / rayleigh < 0.05,
            "{}",
            within.cep50_m
        );
    }

    #[test]
    fn without_uncertainty_every_impact_is_the_plan() {
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let plan = solve(&env, &problem()).unwrap();
        let d = dispersion(
            &env,
            &problem(),
            plan.command_in_s,
            &Uncertainty::default(),
            50,
            1,
        )
        .unwrap();
        assert!(d.r95_m < 1e-6 && d.cep50_m <= d.r95_m);
    }

    #[test]
    fn the_same_seed_gives_the_same_figures() {
        let env = Environment::new(Drag::Linear { k_per_s: 0.1 }, Vector3::zeros());
        let uncertainty = Uncertainty {
            wind_sigma_m_s: 1.0,
            height_sigma_m: 1.0,
            ..Default::default()
        };
        let run = |seed| dispersion(&env, &problem(), 2.0, &uncertainty, 200, seed).unwrap();
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn perfectly_correlated_axes_are_a_valid_covariance() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        let cov = Matrix3::new(0.04, 0.04, 0.0, 0.04, 0.04, 0.0, 0.0, 0.0, 0.0);
        let uncertainty = Uncertainty {
            target_position_cov_m2: cov,
            ..Default::default()
        };
        assert!(dispersion(&env, &problem(), 1.0, &uncertainty, 100, 0).is_ok());
    }

    #[test]
    fn a_covariance_that_is_not_one_is_refused() {
        let env = Environment::new(Drag::None, Vector3::zeros());
        let uncertainty = Uncertainty {
            target_position_cov_m2: -Matrix3::identity(),
            ..Default::default()
        };
        assert_eq!(
            dispersion(&env, &problem(), 0.0, &uncertainty, 100, 0),
            Err(DispersionError::Covariance("target position"))
        );
    }

    #[test]
    fn a_spread_has_the_worst_miss_and_the_mean_offset_of_its_impacts() {
        assert_eq!(Spread::of(&[]), None);
        let impacts = [
            (0.3, Vector3::new(0.3, 0.0, 0.0)),
            (0.5, Vector3::new(0.0, -0.5, 0.0)),
            (0.1, Vector3::new(-0.1, 0.0, 0.0)),
        ];
        let spread = Spread::of(&impacts).unwrap();
        assert_eq!(spread.max_m, 0.5);
        assert_eq!(spread.dispersion.cep50_m, 0.3);
        assert_eq!(spread.dispersion.samples, 3);
        assert!(
            (spread.dispersion.mean_offset_ned_m - Vector3::new(0.2, -0.5, 0.0) / 3.0).norm()
                < 1e-12
        );
        assert!(spread.to_string().contains("max               0.500 m"));
    }
}
