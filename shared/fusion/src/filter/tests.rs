use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::*;
use crate::error_model::ModelForm;

fn observation(t_s: f64, point: Vector3<f64>) -> Observation {
    Observation {
        stamp_ns: (t_s * 1e9) as u64,
        point_ned_m: point,
        camera_ned_m: None,
        features: Features {
            los_elevation_rad: 1.0,
            height_m: 80.0,
            ..Default::default()
        },
    }
}

#[test]
fn the_gain_converges_to_the_analytic_steady_state() {
    // Random walk with constant Q and R per axis: the steady-state prior variance solves
    // P = P R / (P + R) + Q, so P = (Q + sqrt(Q^2 + 4 Q R)) / 2 and K = P / (P + R).
    let (q, r) = (0.02, 0.5);
    let noise = Noise::Constant {
        measurement_m2: r,
        process_m2: q,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let n = Normal::new(0.0, r.sqrt()).unwrap();
    let mut filter = PositionFilter::new(noise, &observation(0.0, Vector3::zeros()))
        .unwrap()
        .with_gate(f64::INFINITY);
    let mut last = None;
    for k in 1..400 {
        let z = Vector3::new(n.sample(&mut rng), n.sample(&mut rng), 0.0);
        last = Some(filter.step(&observation(k as f64 * 0.1, z)).unwrap());
    }
    let prior = (q + (q * q + 4.0 * q * r).sqrt()) / 2.0;
    let expected = prior / (prior + r);
    assert!(
        (last.unwrap().gain - expected).abs() < 1e-9,
        "{} vs {expected}",
        last.unwrap().gain
    );
}

#[test]
fn dac_kf_with_a_constant_error_estimate_is_the_kf_with_eq_20s_covariances() {
    let model = ErrorModel {
        form: ModelForm::Eq15,
        coefficients: [0.0, 0.0, 0.0, 0.8],
        floor_m: 0.05,
    };
    let adaptation = AdaptiveNoise::default();
    let (r, q) = adaptation.covariances(0.8);
    let mut dac = PositionFilter::new(
        Noise::Adaptive { model, adaptation },
        &observation(0.0, Vector3::zeros()),
    )
    .unwrap();
    let mut kf = PositionFilter::new(
        Noise::Constant {
            measurement_m2: r,
            process_m2: q,
        },
        &observation(0.0, Vector3::zeros()),
    )
    .unwrap();
    for k in 1..50 {
        let z = Vector3::new((k as f64 * 0.7).sin(), 0.2 * k as f64, 0.0);
        assert_eq!(
            dac.step(&observation(k as f64 * 0.1, z)),
            kf.step(&observation(k as f64 * 0.1, z))
        );
    }
    assert_eq!(dac.position(), kf.position());
}

#[test]
fn eq_20_trusts_small_errors_and_distrusts_large_ones() {
    let a = AdaptiveNoise::default();
    let (r_small, q_small) = a.covariances(0.1);
    let (r_large, q_large) = a.covariances(3.0);
    assert!(r_small < r_large && q_small > q_large);
    // At zero error R' is epsilon_1 and Q' is lambda_3 / epsilon_2.
    assert_eq!(
        a.covariances(0.0),
        (a.epsilon1_m2, a.lambda3_m3 / a.epsilon2_m)
    );
}

#[test]
fn the_velocity_input_removes_the_lag_on_a_constant_velocity_target() {
    let noise = Noise::Constant {
        measurement_m2: 1.0,
        process_m2: 0.001,
    };
    let velocity = Vector3::new(2.0, -1.0, 0.0);
    let mut filter = PositionFilter::new(noise, &observation(0.0, Vector3::zeros())).unwrap();
    for k in 1..200 {
        let t = k as f64 * 0.1;
        filter.step(&observation(t, velocity * t)).unwrap();
    }
    // With u_k from eq 13 the prediction follows the target, so the estimate converges onto it
    // (a plain random-walk KF with this Q would lag by metres).
    assert!(
        (filter.position() - velocity * 19.9).norm() < 0.05,
        "{}",
        filter.position()
    );
    assert!((filter.velocity() - velocity).norm() < 0.05);
}

#[test]
fn an_outlier_is_gated_out_and_changes_nothing() {
    let noise = Noise::Constant {
        measurement_m2: 0.25,
        process_m2: 0.01,
    };
    let mut filter = PositionFilter::new(noise, &observation(0.0, Vector3::zeros())).unwrap();
    for k in 1..20 {
        filter
            .step(&observation(k as f64 * 0.1, Vector3::zeros()))
            .unwrap();
    }
    let before = (filter.position(), filter.covariance(), filter.last_ns());
    let err = filter
        .step(&observation(2.0, Vector3::new(40.0, 0.0, 0.0)))
        .unwrap_err();
    assert!(matches!(err, StepError::OutsideGate { .. }));
    assert_eq!(
        (filter.position(), filter.covariance(), filter.last_ns()),
        before
    );
}

#[test]
fn the_improved_kf_noise_grows_with_range_and_grazing() {
    let noise = Noise::RangeScaled {
        sigma_at_reference_m: 0.3,
        reference_range_m: 100.0,
        process_m2: 0.05,
    };
    // Straight down from 100 m: the reference case.
    let nadir = Features {
        height_m: 100.0,
        los_elevation_rad: std::f64::consts::FRAC_PI_2,
        ..Default::default()
    };
    assert!((noise.covariances(&nadir).0 - 0.09).abs() < 1e-12);
    // 30 degrees above the ground from 100 m: range 200 m, and 1/sin(30 deg) = 2 more.
    let oblique = Features {
        height_m: 100.0,
        los_elevation_rad: 30f64.to_radians(),
        ..Default::default()
    };
    assert!((noise.covariances(&oblique).0 - (0.3 * 2.0 * 2.0f64).powi(2)).abs() < 1e-9);
}

#[test]
fn stale_and_non_finite_observations_are_refused() {
    let noise = Noise::Constant {
        measurement_m2: 0.25,
        process_m2: 0.01,
    };
    let mut filter = PositionFilter::new(noise, &observation(1.0, Vector3::zeros())).unwrap();
    assert!(matches!(
        filter.step(&observation(1.0, Vector3::zeros())),
        Err(StepError::OutOfOrder { .. })
    ));
    assert_eq!(
        filter.step(&observation(2.0, Vector3::new(f64::NAN, 0.0, 0.0))),
        Err(StepError::NotFinite)
    );
}

/// Improved-KF's noise: sigma grows with the range and the grazing of the line of sight.
fn range_scaled() -> Noise {
    Noise::RangeScaled {
        sigma_at_reference_m: 1.0,
        reference_range_m: 100.0,
        process_m2: 0.5,
    }
}

/// A first observation seen along the ground (grazing angle 0) gives the range-scaled noise an
/// infinite R: it starts nothing, and a later one cannot update with it.
#[test]
fn an_observation_with_no_usable_noise_neither_starts_nor_updates_a_filter() {
    let noise = range_scaled();
    let mut grazing = observation(0.0, Vector3::zeros());
    grazing.features.los_elevation_rad = 0.0;
    assert!(matches!(
        PositionFilter::new(noise, &grazing),
        Err(StepError::NotFinite)
    ));
    let mut filter = PositionFilter::new(noise, &observation(0.0, Vector3::zeros())).unwrap();
    grazing.stamp_ns = 100_000_000;
    assert_eq!(filter.step(&grazing), Err(StepError::NotFinite));
    filter
        .step(&observation(0.2, Vector3::new(0.1, 0.0, 0.0)))
        .unwrap();
    assert!(filter.position().iter().all(|v| v.is_finite()));
}

/// Found by the `fuse_records` fuzz target: a height of 1e99 m gives a finite but absurd R (1e196 m^2) whose
/// innovation covariance has no finite determinant; the update made the track NaN.
#[test]
fn absurd_features_are_refused_before_they_reach_the_update() {
    let noise = range_scaled();
    let mut absurd = observation(0.0, Vector3::zeros());
    absurd.features.height_m = 8e99;
    assert!(PositionFilter::new(noise, &absurd).is_err());
}
