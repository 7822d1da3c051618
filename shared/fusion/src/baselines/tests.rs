use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::*;
use crate::error_model::Features;

fn observation(t_s: f64, n: f64, e: f64, camera: Option<Vector3<f64>>) -> Observation {
    Observation {
        stamp_ns: (t_s * 1e9) as u64,
        point_ned_m: Vector3::new(n, e, 0.0),
        camera_ned_m: camera,
        features: Features::default(),
    }
}

#[test]
fn the_ukf_equals_the_kf_on_a_linear_model() {
    let config = AukfConfig {
        initial_measurement_m2: 0.3,
        acceleration_psd: 0.4,
        forgetting: None,
    };
    let mut ukf = Aukf::new(config, &observation(0.0, 1.0, 2.0, None));
    let (mut x, mut p) = (
        Vector4::new(1.0, 2.0, 0.0, 0.0),
        Matrix4::from_diagonal(&Vector4::new(0.3, 0.3, 4.0, 4.0)),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let noise = Normal::new(0.0, 0.5).unwrap();
    for k in 1..60 {
        let t = k as f64 * 0.1;
        let z = Vector2::new(
            1.0 + 2.0 * t + noise.sample(&mut rng),
            2.0 - t + noise.sample(&mut rng),
        );
        ukf.step(&observation(t, z.x, z.y, None)).unwrap();
        linear_cv_step(&mut x, &mut p, z, 0.1, 0.4, 0.3);
    }
    let (state, covariance) = (ukf.track().state, ukf.track().covariance);
    assert!((state - x).norm() < 1e-9, "{state} vs {x}");
    assert!((covariance - p).norm() < 1e-9);
}

#[test]
fn sage_husa_learns_the_true_measurement_noise() {
    let config = AukfConfig {
        initial_measurement_m2: 4.0,
        acceleration_psd: 0.01,
        forgetting: Some(0.99),
    };
    let mut ukf = Aukf::new(config, &observation(0.0, 0.0, 0.0, None));
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = Normal::new(0.0, 0.3).unwrap();
    for k in 1..3000 {
        let t = k as f64 * 0.1;
        let _ = ukf.step(&observation(
            t,
            noise.sample(&mut rng),
            noise.sample(&mut rng),
            None,
        ));
    }
    let learned = ukf.measurement_cov();
    assert!(
        (learned[(0, 0)] - 0.09).abs() < 0.03 && (learned[(1, 1)] - 0.09).abs() < 0.03,
        "{learned}"
    );
}

#[test]
fn the_ekf_tracks_a_moving_target_from_lines_of_sight() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let noise = Normal::new(0.0, 0.3).unwrap();
    let camera = |t: f64| Vector3::new(-20.0 + 3.0 * t, 5.0, -80.0);
    let target = |t: f64| (2.0 * t, -1.0 + 0.5 * t);
    let mut ekf = Ekf::new(
        EkfConfig {
            los_sigma_rad: 0.004,
            acceleration_psd: 0.05,
        },
        &observation(0.0, target(0.0).0, target(0.0).1, Some(camera(0.0))),
    )
    .unwrap();
    for k in 1..300 {
        let t = k as f64 * 0.1;
        let (n, e) = target(t);
        let _ = ekf.step(&observation(
            t,
            n + noise.sample(&mut rng),
            e + noise.sample(&mut rng),
            Some(camera(t)),
        ));
    }
    let state = ekf.track().state;
    let (n, e) = target(29.9);
    assert!((state.xy() - Vector2::new(n, e)).norm() < 0.3, "{state}");
    assert!(
        (Vector2::new(state[2], state[3]) - Vector2::new(2.0, 0.5)).norm() < 0.2,
        "{state}"
    );
}

#[test]
fn the_ekf_needs_the_camera_position() {
    assert!(matches!(
        Ekf::new(EkfConfig::default(), &observation(0.0, 0.0, 0.0, None)),
        Err(StepError::NoCamera)
    ));
}

#[test]
fn the_constant_velocity_process_noise_is_the_integrated_white_acceleration() {
    let (f, q) = constant_velocity(0.2, 3.0);
    assert_eq!(
        f * Vector4::new(1.0, 2.0, 3.0, 4.0),
        Vector4::new(1.6, 2.8, 3.0, 4.0)
    );
    assert!(
        (q[(0, 0)] - 3.0 * 0.008 / 3.0).abs() < 1e-15
            && (q[(0, 2)] - 3.0 * 0.02).abs() < 1e-15
            && (q[(2, 2)] - 0.6).abs() < 1e-15
    );
}
