//! The world outside the vehicle: the target and distractors on the ground, the wind and the
//! payload once it falls. The vehicle that flies over it is either the simulator's own
//! ([`crate::world::World`]) or an external autopilot's physics, followed over MAVLink; the
//! scene is the same either way, so the camera and the drop are judged the same.

use nalgebra::Vector3;
use rand::Rng;
use trackdrop_ballistics::Drag;

use trackdrop_control::ServoState;

use crate::payload::Payload;
use crate::target::{Distractor, Target};
use crate::vehicle::VehicleState;
use crate::wind::WindModel;
use crate::world::{Truth, WorldConfig};

/// The payload's integration step when it catches up with a release in the past.
const CATCH_UP_STEP_S: f64 = 0.005;

#[derive(Debug, Clone)]
pub struct Scene {
    t_s: f64,
    target: Target,
    distractors: Vec<Distractor>,
    payload_drag: Drag,
    wind: WindModel,
    ground_down_m: f64,
    gust_ned_m_s: Vector3<f64>,
    payload: Payload,
}

impl Scene {
    pub fn new(config: &WorldConfig) -> Self {
        Self {
            t_s: 0.0,
            target: config.target,
            distractors: config.distractors.clone(),
            payload_drag: config.payload_drag,
            wind: config.wind,
            ground_down_m: config.ground_down_m,
            gust_ned_m_s: Vector3::zeros(),
            payload: Payload::Carried,
        }
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    pub fn target(&self) -> &Target {
        &self.target
    }

    pub fn distractors(&self) -> &[Distractor] {
        &self.distractors
    }

    pub fn ground_down_m(&self) -> f64 {
        self.ground_down_m
    }

    pub fn wind(&self) -> &WindModel {
        &self.wind
    }

    /// The wind from now on: an external autopilot's own, so that the payload falls through
    /// the air its vehicle flies in.
    pub fn set_wind(&mut self, wind: WindModel) {
        self.wind = wind;
    }

    /// Everything true now, with the vehicle and gimbal that fly over the scene.
    pub fn truth(&self, vehicle: VehicleState, gimbal: ServoState, gimbal_roll_rad: f64) -> Truth {
        let (target, target_velocity) = self.target_at(self.t_s);
        Truth {
            t_s: self.t_s,
            vehicle,
            gimbal,
            gimbal_roll_rad,
            target_ned_m: target,
            target_velocity_ned_m_s: target_velocity,
            wind_ned_m_s: self.wind_ned_m_s(),
            payload: self.payload,
        }
    }

    /// The air the payload falls through now: the mean wind and the gust.
    pub fn wind_ned_m_s(&self) -> Vector3<f64> {
        self.wind.at(&self.gust_ned_m_s)
    }

    /// The target's position and velocity at `t_s`.
    pub fn target_at(&self, t_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        self.target.motion.at(t_s)
    }

    pub fn payload(&self) -> &Payload {
        &self.payload
    }

    /// Advances the gust and a falling payload by `dt_s`. The gust draws from `rng`, the
    /// world's stream, so that a scene inside the simulator's world flies the trajectory it
    /// always has.
    pub fn step(&mut self, dt_s: f64, rng: &mut impl Rng) {
        self.gust_ned_m_s = self.wind.step_gust(&self.gust_ned_m_s, dt_s, rng);
        self.fall(dt_s);
    }

    fn fall(&mut self, dt_s: f64) {
        let t = self.t_s + dt_s;
        let target = self.target.motion;
        self.payload.step(
            self.payload_drag,
            self.wind_ned_m_s(),
            self.ground_down_m,
            t,
            dt_s,
            |t| target.at(t).0,
        );
        self.t_s = t;
    }

    /// The gripper opened at `at_s` with the carrier there at that speed. A release reported
    /// after the fact (a servo output that arrives a few milliseconds late) starts the fall at
    /// its own time and catches it up to now.
    pub fn release(
        &mut self,
        at_s: f64,
        position_ned_m: Vector3<f64>,
        velocity_ned_m_s: Vector3<f64>,
    ) {
        if self.payload != Payload::Carried {
            return;
        }
        let now = self.t_s;
        let at = at_s.min(now);
        self.payload.release(at, position_ned_m, velocity_ned_m_s);
        self.t_s = at;
        while self.t_s < now - 1e-12 {
            self.fall((now - self.t_s).min(CATCH_UP_STEP_S));
        }
        self.t_s = now;
    }

    /// Moves the scene's clock to `t_s` in steps of at most `step_s` (an external vehicle's
    /// world, on the companion's clock).
    pub fn advance_to(&mut self, t_s: f64, step_s: f64, rng: &mut impl Rng) {
        while self.t_s + 1e-12 < t_s {
            self.step((t_s - self.t_s).min(step_s), rng);
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use trackdrop_ballistics::closed_form::state_at;
    use trackdrop_ballistics::{Environment, PayloadState};

    use super::*;

    fn scene(drag: Drag, wind: Vector3<f64>) -> Scene {
        let mut config = crate::world::tests::config();
        config.payload_drag = drag;
        config.wind = WindModel {
            mean_ned_m_s: wind,
            ..WindModel::default()
        };
        Scene::new(&config)
    }

    #[test]
    fn a_late_reported_release_falls_from_its_own_time() {
        let drag = Drag::Linear { k_per_s: 0.2 };
        let wind = Vector3::new(2.0, -1.0, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut late = scene(drag, wind);
        late.advance_to(3.0, 0.005, &mut rng);
        let (start, velocity) = (Vector3::new(5.0, 1.0, -20.0), Vector3::new(3.0, 0.5, 0.0));
        // The servo moved at 2.96 s; its report arrives at 3.00 s.
        late.release(2.96, start, velocity);
        late.advance_to(3.5, 0.005, &mut rng);
        let Payload::Falling {
            released_at_s,
            state,
            ..
        } = *late.payload()
        else {
            panic!("not falling: {:?}", late.payload());
        };
        assert_eq!(released_at_s, 2.96);
        let expected = state_at(
            &Environment::new(drag, wind),
            &PayloadState {
                position_ned_m: start,
                velocity_ned_m_s: velocity,
            },
            3.5 - 2.96,
        )
        .unwrap();
        assert!(
            (state.position_ned_m - expected.position_ned_m).norm() < 1e-6,
            "{} against {}",
            state.position_ned_m,
            expected.position_ned_m
        );
        assert!((late.time_s() - 3.5).abs() < 1e-9);
    }

    #[test]
    fn there_is_one_payload_to_release() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut scene = scene(Drag::None, Vector3::zeros());
        scene.advance_to(1.0, 0.01, &mut rng);
        scene.release(1.0, Vector3::new(0.0, 0.0, -10.0), Vector3::zeros());
        scene.advance_to(1.1, 0.01, &mut rng);
        let first = *scene.payload();
        scene.release(1.1, Vector3::new(50.0, 0.0, -10.0), Vector3::zeros());
        assert_eq!(*scene.payload(), first);
    }
}
