//! What the autopilot's estimator would report about the true vehicle: GPS with white noise and
//! a slowly wandering bias, a barometric height with a fixed per-run bias (the paper finds
//! altitude the least accurate input), attitude and gyro noise, and a delivery latency with
//! jitter. Readings carry the time they describe, and the time they arrive.

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use trackdrop_geometry::frames::ned_from_body_euler;

use crate::vehicle::VehicleState;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    pub gps_sigma_m: f64,
    pub gps_bias_sigma_m: f64,
    pub gps_bias_time_constant_s: f64,
    pub velocity_sigma_m_s: f64,
    pub baro_sigma_m: f64,
    pub baro_bias_sigma_m: f64,
    pub attitude_sigma_rad: f64,
    pub gyro_sigma_rad_s: f64,
    /// From the moment a state describes to its arrival at the companion computer.
    pub latency_s: f64,
    /// Uniform spread added to the latency.
    pub jitter_s: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            gps_sigma_m: 0.05,
            gps_bias_sigma_m: 0.3,
            gps_bias_time_constant_s: 60.0,
            velocity_sigma_m_s: 0.05,
            baro_sigma_m: 0.05,
            baro_bias_sigma_m: 0.5,
            attitude_sigma_rad: 0.002,
            gyro_sigma_rad_s: 0.005,
            latency_s: 0.01,
            jitter_s: 0.004,
        }
    }
}

impl SensorModel {
    /// A model that reports the truth at once; for tests and for isolating one error source.
    pub fn perfect() -> Self {
        Self {
            gps_sigma_m: 0.0,
            gps_bias_sigma_m: 0.0,
            velocity_sigma_m_s: 0.0,
            baro_sigma_m: 0.0,
            baro_bias_sigma_m: 0.0,
            attitude_sigma_rad: 0.0,
            gyro_sigma_rad_s: 0.0,
            latency_s: 0.0,
            jitter_s: 0.0,
            ..Default::default()
        }
    }

    /// An integration built for precision: RTK GPS (2 cm of noise and of wandering bias, velocity
    /// to 2 cm/s) and the height from a downward rangefinder (0.1 m per reading, no bias held
    /// over the run: the `baro_*` fields describe whatever gives the height); attitude, gyro and
    /// latency as they were.
    pub fn with_rtk_and_rangefinder(self) -> Self {
        Self {
            gps_sigma_m: 0.02,
            gps_bias_sigma_m: 0.02,
            velocity_sigma_m_s: 0.02,
            baro_sigma_m: 0.1,
            baro_bias_sigma_m: 0.0,
            ..self
        }
    }

    /// The errors that persist over a run, drawn once at its start.
    pub fn draw_biases(&self, rng: &mut impl Rng) -> SensorBiases {
        let mut z = || -> f64 { StandardNormal.sample(rng) };
        SensorBiases {
            gps_ned_m: Vector3::new(z(), z(), 0.0) * self.gps_bias_sigma_m,
            baro_m: z() * self.baro_bias_sigma_m,
        }
    }

    /// Lets the GPS bias wander for `dt_s` (first-order Gauss-Markov, stationary sigma).
    pub fn step_biases(&self, biases: &mut SensorBiases, dt_s: f64, rng: &mut impl Rng) {
        let keep = (-dt_s / self.gps_bias_time_constant_s).exp();
        let spread = self.gps_bias_sigma_m * (1.0 - keep * keep).sqrt();
        let mut z = || -> f64 { StandardNormal.sample(rng) };
        biases.gps_ned_m = biases.gps_ned_m * keep + Vector3::new(z(), z(), 0.0) * spread;
    }

    /// How long after `measured_at_s` a reading arrives.
    pub fn delay_s(&self, rng: &mut impl Rng) -> f64 {
        self.latency_s + self.jitter_s * rng.gen_range(0.0..=1.0)
    }

    /// The estimator's view of `truth` at `t_s`, over ground at `ground_down_m`.
    pub fn read(
        &self,
        truth: &VehicleState,
        biases: &SensorBiases,
        ground_down_m: f64,
        t_s: f64,
        rng: &mut impl Rng,
    ) -> StateReading {
        let mut z = || -> f64 { StandardNormal.sample(rng) };
        let noise3 = |z: &mut dyn FnMut() -> f64, sigma: f64| Vector3::new(z(), z(), z()) * sigma;
        let mut position =
            truth.position_ned_m + biases.gps_ned_m + noise3(&mut z, self.gps_sigma_m);
        position.z = truth.position_ned_m.z - biases.baro_m + self.baro_sigma_m * z();
        let tilt_error = noise3(&mut z, self.attitude_sigma_rad);
        StateReading {
            measured_at_s: t_s,
            position_ned_m: position,
            velocity_ned_m_s: truth.velocity_ned_m_s + noise3(&mut z, self.velocity_sigma_m_s),
            height_above_ground_m: ground_down_m - position.z,
            ned_from_body: truth.ned_from_body
                * ned_from_body_euler(tilt_error.x, tilt_error.y, tilt_error.z),
            body_rates_rad_s: truth.body_rates_rad_s + noise3(&mut z, self.gyro_sigma_rad_s),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorBiases {
    /// Horizontal GPS bias.
    pub gps_ned_m: Vector3<f64>,
    /// The barometer reads this much too high.
    pub baro_m: f64,
}

/// The vehicle state as the autopilot reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateReading {
    pub measured_at_s: f64,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub height_above_ground_m: f64,
    pub ned_from_body: UnitQuaternion<f64>,
    pub body_rates_rad_s: Vector3<f64>,
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn perfect_sensors_report_the_truth_and_noisy_ones_their_sigma() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let truth = VehicleState::at_rest(Vector3::new(3.0, 4.0, -20.0), 0.5);
        let perfect = SensorModel::perfect();
        let biases = perfect.draw_biases(&mut rng);
        let r = perfect.read(&truth, &biases, 0.0, 1.0, &mut rng);
        assert_eq!(r.position_ned_m, truth.position_ned_m);
        assert_eq!(r.height_above_ground_m, 20.0);
        assert!(r.ned_from_body.angle_to(&truth.ned_from_body) < 1e-12);
        assert_eq!(perfect.delay_s(&mut rng), 0.0);

        let noisy = SensorModel {
            gps_sigma_m: 0.5,
            baro_bias_sigma_m: 0.0,
            ..perfect
        };
        let n = 20_000;
        let sum2: f64 = (0..n)
            .map(|_| {
                let r = noisy.read(&truth, &biases, 0.0, 1.0, &mut rng);
                (r.position_ned_m.x - 3.0).powi(2)
            })
            .sum();
        assert!(((sum2 / n as f64).sqrt() - 0.5).abs() < 0.02);
    }

    #[test]
    fn the_baro_bias_holds_for_the_run_and_the_gps_bias_wanders() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let model = SensorModel {
            gps_sigma_m: 0.0,
            baro_sigma_m: 0.0,
            gps_bias_time_constant_s: 5.0,
            ..SensorModel::default()
        };
        let truth = VehicleState::at_rest(Vector3::new(0.0, 0.0, -80.0), 0.0);
        let mut biases = model.draw_biases(&mut rng);
        let first = biases;
        let heights: Vec<f64> = (0..100)
            .map(|_| {
                model.step_biases(&mut biases, 0.5, &mut rng);
                model
                    .read(&truth, &biases, 0.0, 0.0, &mut rng)
                    .height_above_ground_m
            })
            .collect();
        assert!(heights
            .iter()
            .all(|h| (h - (80.0 + first.baro_m)).abs() < 1e-9));
        assert!((biases.gps_ned_m - first.gps_ned_m).norm() > 1e-3);
    }
}
