//! What an engagement's planner and hardware are told and do, as named error sources with
//! their sizes. The oracle gives the planner the scenario's true mean wind and the world's
//! drag, opens the gripper exactly when planned and loses no frame; the realistic inputs are
//! what a vehicle lives with. Each run draws its own errors from its seed.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;
use trackdrop_sim::scenario::CameraSpec;

/// The error sources of one campaign, each with its size (one sigma unless said).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InputErrors {
    pub name: &'static str,
    /// Of the planner's wind, per horizontal axis: an autopilot's estimate (ArduPilot's WIND
    /// message, PX4's wind estimator) against the scenario's true mean wind.
    pub wind_sigma_m_s: f64,
    /// Of the payload's drag coefficient around the planner's nominal, as a fraction.
    pub drag_sigma_fraction: f64,
    /// Of the gripper's opening delay around the planned release latency.
    pub gripper_sigma_s: f64,
    /// Frames lost between the camera and the detector, at least (the scenario's if larger).
    pub frame_drop_probability: f64,
    /// Whether each frame's latency varies by the scenario's `camera.jitter_s`.
    pub camera_jitter: bool,
}

impl InputErrors {
    pub const ORACLE: Self = Self {
        name: "oracle",
        wind_sigma_m_s: 0.0,
        drag_sigma_fraction: 0.0,
        gripper_sigma_s: 0.0,
        frame_drop_probability: 0.0,
        camera_jitter: false,
    };

    pub const REALISTIC: Self = Self {
        name: "realistic",
        wind_sigma_m_s: 0.5,
        drag_sigma_fraction: 0.1,
        gripper_sigma_s: 0.01,
        frame_drop_probability: 0.01,
        camera_jitter: true,
    };

    /// The oracle, each realistic error source alone, then all of them: the rows of a
    /// breakdown of what each costs. A run draws the same numbers whichever of these it gets,
    /// so the rows differ by their sources alone.
    pub fn breakdown() -> [Self; 6] {
        let (o, r) = (Self::ORACLE, Self::REALISTIC);
        [
            o,
            Self {
                name: "wind estimate only",
                wind_sigma_m_s: r.wind_sigma_m_s,
                ..o
            },
            Self {
                name: "drag only",
                drag_sigma_fraction: r.drag_sigma_fraction,
                ..o
            },
            Self {
                name: "gripper only",
                gripper_sigma_s: r.gripper_sigma_s,
                ..o
            },
            Self {
                name: "frames only",
                frame_drop_probability: r.frame_drop_probability,
                camera_jitter: r.camera_jitter,
                ..o
            },
            r,
        ]
    }

    /// The scenario's camera as these inputs deliver its frames to the detector: losing at
    /// least `frame_drop_probability` of them (none for inputs that honour neither loss nor
    /// jitter) and jittering them only if `camera_jitter`.
    pub fn camera(&self, spec: &CameraSpec) -> CameraSpec {
        let lossy = self.camera_jitter || self.frame_drop_probability > 0.0;
        CameraSpec {
            drop_probability: if lossy {
                spec.drop_probability.max(self.frame_drop_probability)
            } else {
                0.0
            },
            jitter_s: if self.camera_jitter {
                spec.jitter_s
            } else {
                0.0
            },
            ..spec.clone()
        }
    }

    /// One run's draws, from a stream of its own so that the world's draws are those of the
    /// oracle run with the same seed.
    pub fn draw(&self, seed: u64) -> Drawn {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(11);
        let mut normal = || -> f64 { rng.sample(StandardNormal) };
        Drawn {
            wind_error_ned_m_s: Vector3::new(normal(), normal(), 0.0) * self.wind_sigma_m_s,
            drag_factor: (1.0 + normal() * self.drag_sigma_fraction).max(0.0),
            gripper_error_s: normal() * self.gripper_sigma_s,
        }
    }
}

/// One run's errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drawn {
    /// Added to the true mean wind to make the planner's.
    pub wind_error_ned_m_s: Vector3<f64>,
    /// The world's drag is the planner's nominal times this.
    pub drag_factor: f64,
    /// Added to the planned release latency to make the gripper's.
    pub gripper_error_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oracle_draws_nothing_and_the_realistic_errors_have_their_sizes() {
        let none = InputErrors::ORACLE.draw(3);
        assert_eq!(
            (
                none.wind_error_ned_m_s,
                none.drag_factor,
                none.gripper_error_s
            ),
            (Vector3::zeros(), 1.0, 0.0)
        );
        let draws: Vec<Drawn> = (0..4000).map(|s| InputErrors::REALISTIC.draw(s)).collect();
        let sigma = |f: &dyn Fn(&Drawn) -> f64| {
            let mean = draws.iter().map(f).sum::<f64>() / draws.len() as f64;
            let var = draws.iter().map(|d| (f(d) - mean).powi(2)).sum::<f64>();
            (mean, (var / (draws.len() - 1) as f64).sqrt())
        };
        // Standard errors at n = 4000: 1.6% of sigma for the mean, 1.1% for sigma.
        let (north_mean, north) = sigma(&|d| d.wind_error_ned_m_s.x);
        let (_, east) = sigma(&|d| d.wind_error_ned_m_s.y);
        let (drag_mean, drag) = sigma(&|d| d.drag_factor);
        let (_, gripper) = sigma(&|d| d.gripper_error_s);
        assert!(
            north_mean.abs() < 0.03 && (north - 0.5).abs() < 0.02,
            "{north_mean} {north}"
        );
        assert!((east - 0.5).abs() < 0.02, "{east}");
        assert!((drag_mean - 1.0).abs() < 0.006 && (drag - 0.1).abs() < 0.004);
        assert!((gripper - 0.01).abs() < 0.0004, "{gripper}");
        assert!(draws.iter().all(|d| d.wind_error_ned_m_s.z == 0.0));
        // Each run its own draw, the same for the same seed.
        assert_ne!(draws[0], draws[1]);
        assert_eq!(InputErrors::REALISTIC.draw(0), draws[0]);
    }

    #[test]
    fn the_breakdown_has_each_source_alone_between_the_oracle_and_all() {
        let rows = InputErrors::breakdown();
        assert_eq!(
            (rows[0], rows[5]),
            (InputErrors::ORACLE, InputErrors::REALISTIC)
        );
        let wind = rows[1].draw(7).wind_error_ned_m_s;
        assert_eq!(wind, InputErrors::REALISTIC.draw(7).wind_error_ned_m_s);
        assert_eq!(rows[1].draw(7).drag_factor, 1.0);
        assert_eq!(
            rows[2].draw(7).drag_factor,
            InputErrors::REALISTIC.draw(7).drag_factor
        );
        assert_eq!(rows[2].draw(7).wind_error_ned_m_s, Vector3::zeros());
        assert!(rows[4].camera_jitter && rows[4].gripper_sigma_s == 0.0);
    }
}
