//! Geolocated observations with known true errors, without rendering: the UAV and gimbal move
//! in closed form, the camera sees the true target, and the geolocator is fed what the sensors
//! would report. The errors come from physical causes, so an error model can (or cannot) explain
//! them: the attitude and gimbal angles are sampled at a slightly wrong time (error growing with
//! the pitch and gimbal rates), GPS reports the position with noise and a latency (error growing
//! with speed), the barometer has a bias (error growing as the line of sight flattens), and the
//! detector has pixel noise. A rangefinder can stand in for the barometer: noise on every
//! reading, no bias held over the run.

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use trackdrop_fusion::Observation;
use trackdrop_geometry::frames::{ned_from_body_euler, wrap_pi};
use trackdrop_geometry::ground::Ground;
use trackdrop_geometry::{CameraModel, Geolocator, GimbalJoints, Mount, Pose};

use crate::target::TargetMotion;

/// How the UAV and its gimbal move during one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Platform {
    pub start_ned_m: Vector3<f64>,
    pub height_m: f64,
    pub speed_m_s: f64,
    pub heading_rad: f64,
    /// Pitch oscillation (vibration, gusts): the source of w_p.
    pub pitch_amplitude_rad: f64,
    pub pitch_frequency_hz: f64,
    /// A scan the gimbal adds to pointing at the target: the source of w_g.
    pub scan_amplitude_rad: f64,
    pub scan_frequency_hz: f64,
}

/// What the sensors get wrong.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sensors {
    /// Misalignment between the exposure and the attitude/gimbal sample used for it.
    pub timing_sigma_s: f64,
    pub pixel_sigma_px: f64,
    pub gps_sigma_m: f64,
    /// GPS reports where the UAV was this long ago.
    pub gps_latency_s: f64,
    /// One bias per run: the barometer's.
    pub baro_bias_sigma_m: f64,
    /// Noise on every height reading: a rangefinder's.
    pub height_sigma_m: f64,
    pub attitude_sigma_rad: f64,
    pub gimbal_sigma_rad: f64,
}

impl Default for Sensors {
    fn default() -> Self {
        Self {
            timing_sigma_s: 0.02,
            pixel_sigma_px: 1.0,
            gps_sigma_m: 0.1,
            gps_latency_s: 0.04,
            baro_bias_sigma_m: 0.5,
            height_sigma_m: 0.0,
            attitude_sigma_rad: 0.001,
            gimbal_sigma_rad: 0.0005,
        }
    }
}

impl Sensors {
    /// The autopilot's height from a downward rangefinder instead of the barometer (ArduPilot
    /// `EK3_SRC1_POSZ = 2`, PX4 `EKF2_HGT_REF = 2`), the rest as they were: a LiDAR's 0.1 m per
    /// reading, no bias held over the run.
    pub fn with_rangefinder(self) -> Self {
        Self {
            baro_bias_sigma_m: 0.0,
            height_sigma_m: 0.1,
            ..self
        }
    }
}

/// One observation and the truth it should have found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Simulated {
    pub observation: Observation,
    pub truth_ned_m: Vector3<f64>,
    pub truth_velocity_ned_m_s: Vector3<f64>,
    /// Horizontal distance between the observation and the truth.
    pub error_m: f64,
}

impl Platform {
    fn direction(&self) -> Vector3<f64> {
        Vector3::new(self.heading_rad.cos(), self.heading_rad.sin(), 0.0)
    }

    fn position_at(&self, t: f64) -> Vector3<f64> {
        self.start_ned_m
            + self.direction() * (self.speed_m_s * t)
            + Vector3::new(0.0, 0.0, -self.height_m)
    }

    fn pitch_rate_hz(&self) -> f64 {
        std::f64::consts::TAU * self.pitch_frequency_hz
    }

    fn attitude_at(&self, t: f64) -> UnitQuaternion<f64> {
        ned_from_body_euler(
            0.0,
            self.pitch_amplitude_rad * (self.pitch_rate_hz() * t).sin(),
            self.heading_rad,
        )
    }

    /// The joints that point the camera at `target`, plus the scan.
    fn joints_at(&self, t: f64, target: &Vector3<f64>) -> GimbalJoints {
        let los = self.attitude_at(t).inverse() * (target - self.position_at(t));
        let ws = std::f64::consts::TAU * self.scan_frequency_hz;
        GimbalJoints {
            yaw_rad: los.y.atan2(los.x) + self.scan_amplitude_rad * (ws * t).sin(),
            tilt_rad: los.xy().norm().atan2(los.z) + self.scan_amplitude_rad * (ws * t).cos(),
        }
    }

    /// The pose at time `t`, with the gimbal pointing at `target` plus its scan.
    fn pose_at(&self, t: f64, target: &Vector3<f64>) -> Pose {
        let h = 1e-4;
        let (before, after) = (self.joints_at(t - h, target), self.joints_at(t + h, target));
        let wp = self.pitch_rate_hz();
        Pose {
            position_ned_m: self.position_at(t),
            ned_from_body: self.attitude_at(t),
            velocity_ned_m_s: self.direction() * self.speed_m_s,
            body_rates_rad_s: Vector3::new(
                0.0,
                self.pitch_amplitude_rad * wp * (wp * t).cos(),
                0.0,
            ),
            joints: self.joints_at(t, target),
            gimbal_roll_rad: 0.0,
            joint_rates_rad_s: (
                wrap_pi(after.yaw_rad - before.yaw_rad) / (2.0 * h),
                (after.tilt_rad - before.tilt_rad) / (2.0 * h),
            ),
        }
    }
}

fn draw(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    Normal::new(0.0, sigma.max(0.0)).map_or(0.0, |n| n.sample(rng))
}

/// Produces observations of one target from one platform run.
pub struct ObservationSim {
    geolocator: Geolocator,
    sensors: Sensors,
    rng: ChaCha8Rng,
    /// The rangefinder's noise, on a stream of its own so that every other error is drawn as
    /// the same seed draws it without one.
    height_rng: ChaCha8Rng,
}

impl ObservationSim {
    /// The paper's camera: 640x480, here with a 500 px focal length and no distortion.
    pub fn new(sensors: Sensors, seed: u64) -> Self {
        Self {
            geolocator: Geolocator {
                camera: CameraModel::ideal(500.0, 640, 480).expect("valid camera"),
                mount: Mount::default(),
                ground: Ground::Flat { down_m: 0.0 },
                horizon_margin_rad: 2f64.to_radians(),
            },
            sensors,
            rng: ChaCha8Rng::seed_from_u64(seed),
            height_rng: {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(1);
                rng
            },
        }
    }

    fn normal(&mut self, sigma: f64) -> f64 {
        draw(&mut self.rng, sigma)
    }

    /// Observations at `rate_hz` for `duration_s`; frames where the target is out of view or
    /// the geolocation refuses are skipped, as a detector would miss them.
    pub fn run(
        &mut self,
        platform: &Platform,
        target: &TargetMotion,
        duration_s: f64,
        rate_hz: f64,
    ) -> Vec<Simulated> {
        let baro_bias = self.normal(self.sensors.baro_bias_sigma_m);
        let steps = (duration_s * rate_hz) as usize;
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            // Detections do not come on a perfect clock either.
            let t = (k as f64 + 0.2 * self.rng.gen_range(-1.0..1.0)) / rate_hz + 1.0;
            let (truth, truth_velocity) = target.at(t);
            let true_pose = platform.pose_at(t, &truth);
            let Ok(pixel) = self.geolocator.pixel_of(&truth, &true_pose) else {
                continue;
            };
            let pixel = pixel
                + Vector2::new(
                    self.normal(self.sensors.pixel_sigma_px),
                    self.normal(self.sensors.pixel_sigma_px),
                );
            let skew = self.normal(self.sensors.timing_sigma_s);
            let mut measured = platform.pose_at(t + skew, &target.at(t + skew).0);
            let late = platform.pose_at(t - self.sensors.gps_latency_s, &truth);
            measured.position_ned_m = late.position_ned_m
                + Vector3::new(
                    self.normal(self.sensors.gps_sigma_m),
                    self.normal(self.sensors.gps_sigma_m),
                    baro_bias,
                );
            measured.ned_from_body *= ned_from_body_euler(
                self.normal(self.sensors.attitude_sigma_rad),
                self.normal(self.sensors.attitude_sigma_rad),
                self.normal(self.sensors.attitude_sigma_rad),
            );
            measured.joints.yaw_rad += self.normal(self.sensors.gimbal_sigma_rad);
            measured.joints.tilt_rad += self.normal(self.sensors.gimbal_sigma_rad);
            measured.position_ned_m.z += draw(&mut self.height_rng, self.sensors.height_sigma_m);
            let Ok(fix) = self.geolocator.locate(pixel, &measured) else {
                continue;
            };
            out.push(Simulated {
                observation: Observation {
                    stamp_ns: (t * 1e9) as u64,
                    point_ned_m: fix.point_ned_m,
                    camera_ned_m: Some(fix.camera_position_ned_m),
                    features: fix.features,
                },
                truth_ned_m: truth,
                truth_velocity_ned_m_s: truth_velocity,
                error_m: (fix.point_ned_m - truth).xy().norm(),
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn platform() -> Platform {
        Platform {
            start_ned_m: Vector3::new(-40.0, 0.0, 0.0),
            height_m: 80.0,
            speed_m_s: 3.0,
            heading_rad: 0.0,
            pitch_amplitude_rad: 0.03,
            pitch_frequency_hz: 1.0,
            scan_amplitude_rad: 0.05,
            scan_frequency_hz: 0.5,
        }
    }

    #[test]
    fn perfect_sensors_see_the_truth() {
        let perfect = Sensors {
            timing_sigma_s: 0.0,
            pixel_sigma_px: 0.0,
            gps_sigma_m: 0.0,
            gps_latency_s: 0.0,
            baro_bias_sigma_m: 0.0,
            height_sigma_m: 0.0,
            attitude_sigma_rad: 0.0,
            gimbal_sigma_rad: 0.0,
        };
        let target = TargetMotion::ConstantVelocity {
            start_ned_m: Vector3::new(5.0, 3.0, 0.0),
            velocity_ned_m_s: Vector3::new(1.0, 0.5, 0.0),
        };
        let observations = ObservationSim::new(perfect, 1).run(&platform(), &target, 5.0, 15.0);
        assert!(observations.len() > 60);
        for o in &observations {
            assert!(o.error_m < 1e-6, "{}", o.error_m);
        }
    }

    #[test]
    fn the_features_report_the_platforms_motion() {
        let target = TargetMotion::Stopped {
            at_ned_m: Vector3::new(10.0, 0.0, 0.0),
        };
        let observations =
            ObservationSim::new(Sensors::default(), 2).run(&platform(), &target, 10.0, 20.0);
        let max = |f: fn(&trackdrop_geometry::features::Features) -> f64| {
            observations
                .iter()
                .map(|o| f(&o.observation.features))
                .fold(0.0, f64::max)
        };
        // Pitch rate amplitude 0.03 * 2 pi = 0.19 rad/s; speed 3 m/s; height about 80 m.
        assert!((max(|f| f.pitch_rate_rad_s) - 0.03 * std::f64::consts::TAU).abs() < 0.03);
        assert!((observations[0].observation.features.ground_speed_m_s - 3.0).abs() < 1e-9);
        assert!((max(|f| f.height_m) - 80.0).abs() < 2.0);
        assert!(max(|f| f.gimbal_rate_rad_s) > 0.1);
    }

    #[test]
    fn a_rangefinder_trades_the_runs_bias_for_noise() {
        let target = TargetMotion::Stopped {
            at_ned_m: Vector3::new(30.0, 0.0, 0.0),
        };
        let hovering = Platform {
            speed_m_s: 0.0,
            pitch_amplitude_rad: 0.0,
            scan_amplitude_rad: 0.0,
            ..platform()
        };
        let height_only = |sensors: Sensors| Sensors {
            timing_sigma_s: 0.0,
            pixel_sigma_px: 0.0,
            gps_sigma_m: 0.0,
            gps_latency_s: 0.0,
            attitude_sigma_rad: 0.0,
            gimbal_sigma_rad: 0.0,
            ..sensors
        };
        // Along the line of sight a height error dh moves the fix by dh d / h: d = 70 m, h = 80 m.
        let along = |sensors: Sensors| -> Vec<f64> {
            ObservationSim::new(height_only(sensors), 4)
                .run(&hovering, &target, 10.0, 15.0)
                .iter()
                .map(|o| o.observation.point_ned_m.x - o.truth_ned_m.x)
                .collect()
        };
        let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
        let rms = |e: &[f64]| (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();

        let barometer = along(Sensors::default());
        assert!(mean(&barometer).abs() > 1e-3);
        assert!(barometer
            .iter()
            .all(|e| (e - mean(&barometer)).abs() < 1e-6));

        let rangefinder = along(Sensors::default().with_rangefinder());
        let expected_rms = 0.1 * 70.0 / 80.0;
        assert!(
            (rms(&rangefinder) - expected_rms).abs() < 0.015,
            "{}",
            rms(&rangefinder)
        );
        assert!(mean(&rangefinder).abs() < 0.03, "{}", mean(&rangefinder));
    }

    #[test]
    fn a_rangefinder_leaves_every_other_error_as_the_seed_draws_it() {
        let target = TargetMotion::ConstantVelocity {
            start_ned_m: Vector3::new(5.0, 3.0, 0.0),
            velocity_ned_m_s: Vector3::new(1.0, 0.5, 0.0),
        };
        let run = |sensors: Sensors| {
            ObservationSim::new(sensors, 9).run(&platform(), &target, 10.0, 15.0)
        };
        let unbiased = Sensors {
            baro_bias_sigma_m: 0.0,
            ..Sensors::default()
        };
        let barometer = run(unbiased);
        let rangefinder = run(Sensors {
            height_sigma_m: 1e-12,
            ..unbiased
        });
        assert_eq!(barometer.len(), rangefinder.len());
        for (b, r) in barometer.iter().zip(&rangefinder) {
            assert_eq!(b.observation.stamp_ns, r.observation.stamp_ns);
            assert!((b.error_m - r.error_m).abs() < 1e-9);
        }
    }

    #[test]
    fn errors_grow_with_the_gimbal_rate() {
        let target = TargetMotion::Stopped {
            at_ned_m: Vector3::new(10.0, 0.0, 0.0),
        };
        let mean_error = |scan_frequency_hz: f64| {
            let p = Platform {
                scan_frequency_hz,
                scan_amplitude_rad: 0.08,
                pitch_amplitude_rad: 0.0,
                speed_m_s: 0.0,
                ..platform()
            };
            let o = ObservationSim::new(
                Sensors {
                    baro_bias_sigma_m: 0.0,
                    ..Default::default()
                },
                3,
            )
            .run(&p, &target, 20.0, 15.0);
            o.iter().map(|o| o.error_m).sum::<f64>() / o.len() as f64
        };
        assert!(mean_error(1.0) > 2.0 * mean_error(0.05));
    }
}
