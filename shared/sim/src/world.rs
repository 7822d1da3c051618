//! The simulated world: the vehicle and its gimbal over the [`Scene`] (the target and
//! distractors, the wind and the payload), advanced in fixed steps; and the sensors that report
//! on it.
//!
//! Two random streams per seed: one drives the world (vibration, gusts, bias drift), the other
//! the measurements, so that the truth of a run does not depend on how often anyone reads a
//! sensor; a real-time run and a fast run of one scenario fly the same trajectory.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use trackdrop_ballistics::Drag;
use trackdrop_control::{Rates, ServoModel, ServoState};
use trackdrop_geometry::{GimbalJoints, Mount, Pose};

use crate::payload::Payload;
use crate::scene::Scene;
use crate::sensors::{SensorBiases, SensorModel, StateReading};
use crate::target::{Distractor, Target};
use crate::vehicle::{Setpoint, VehicleModel, VehicleState};
use crate::wind::WindModel;

/// Everything about the world that a scenario sets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    pub start_ned_m: Vector3<f64>,
    #[serde(default)]
    pub start_yaw_rad: f64,
    #[serde(default)]
    pub vehicle: VehicleModel,
    #[serde(default)]
    pub gimbal: ServoModel,
    #[serde(default)]
    pub gimbal_start: GimbalJoints,
    #[serde(default)]
    pub mount: Mount,
    pub target: Target,
    #[serde(default)]
    pub distractors: Vec<Distractor>,
    #[serde(default = "WorldConfig::default_drag")]
    pub payload_drag: Drag,
    #[serde(default)]
    pub wind: WindModel,
    #[serde(default)]
    pub sensors: SensorModel,
    /// Flat ground at this down coordinate.
    #[serde(default)]
    pub ground_down_m: f64,
}

impl WorldConfig {
    fn default_drag() -> Drag {
        Drag::Linear { k_per_s: 0.05 }
    }
}

/// What the world is told each step: the autopilot's setpoint and the gimbal's rate command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Commands {
    pub setpoint: Setpoint,
    pub gimbal_rates: Rates,
    /// Where the gimbal's roll servo is driven (0 on a gimbal without one).
    pub gimbal_roll_rad: f64,
}

/// A gimbal reading: joint angles as the encoders report them, and the commanded-and-achieved
/// rates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GimbalReading {
    pub measured_at_s: f64,
    pub joints: GimbalJoints,
    pub roll_rad: f64,
    pub rates: Rates,
}

/// The true state of everything at one moment; for evaluation and tests, never for the stack.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub t_s: f64,
    pub vehicle: VehicleState,
    pub gimbal: ServoState,
    /// The roll joint, about the optical axis.
    pub gimbal_roll_rad: f64,
    pub target_ned_m: Vector3<f64>,
    pub target_velocity_ned_m_s: Vector3<f64>,
    pub wind_ned_m_s: Vector3<f64>,
    pub payload: Payload,
}

pub struct World {
    config: WorldConfig,
    t_s: f64,
    vehicle: VehicleState,
    gimbal: ServoState,
    gimbal_roll_rad: f64,
    scene: Scene,
    biases: SensorBiases,
    world_rng: ChaCha8Rng,
    sensor_rng: ChaCha8Rng,
}

impl World {
    pub fn new(config: WorldConfig, seed: u64) -> Self {
        let mut world_rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sensor_rng = ChaCha8Rng::seed_from_u64(seed);
        world_rng.set_stream(1);
        sensor_rng.set_stream(2);
        let biases = config.sensors.draw_biases(&mut world_rng);
        Self {
            t_s: 0.0,
            vehicle: VehicleState::at_rest(config.start_ned_m, config.start_yaw_rad),
            gimbal: ServoState {
                angles: config.gimbal_start,
                rates: Rates::default(),
            },
            gimbal_roll_rad: 0.0,
            scene: Scene::new(&config),
            biases,
            world_rng,
            sensor_rng,
            config,
        }
    }

    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Advances everything by `dt_s` under `commands`.
    pub fn step(&mut self, dt_s: f64, commands: &Commands) {
        let t = self.t_s + dt_s;
        let cfg = &self.config;
        self.vehicle = cfg.vehicle.step(
            &self.vehicle,
            &commands.setpoint,
            t,
            dt_s,
            &mut self.world_rng,
        );
        if self.vehicle.position_ned_m.z > cfg.ground_down_m {
            // Standing on the ground: it pushes back.
            self.vehicle.position_ned_m.z = cfg.ground_down_m;
            self.vehicle.velocity_ned_m_s = Vector3::zeros();
        }
        self.gimbal = cfg.gimbal.step(&self.gimbal, commands.gimbal_rates, dt_s);
        // The roll servo follows its demand with the other servos' lag.
        let blend = 1.0 - (-dt_s / cfg.gimbal.time_constant_s).exp();
        self.gimbal_roll_rad += (commands.gimbal_roll_rad - self.gimbal_roll_rad) * blend;
        // The gust, then the biases: the world stream's order since the first scenario.
        self.scene.step(dt_s, &mut self.world_rng);
        cfg.sensors
            .step_biases(&mut self.biases, dt_s, &mut self.world_rng);
        self.t_s = t;
    }

    /// Opens the gripper now.
    pub fn release(&mut self) {
        self.scene.release(
            self.t_s,
            self.vehicle.position_ned_m,
            self.vehicle.velocity_ned_m_s,
        );
    }

    pub fn payload(&self) -> &Payload {
        self.scene.payload()
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    pub fn vehicle(&self) -> &VehicleState {
        &self.vehicle
    }

    pub fn truth(&self) -> Truth {
        self.scene
            .truth(self.vehicle, self.gimbal, self.gimbal_roll_rad)
    }

    /// The true pose of the camera platform, as the geolocator would want to know it.
    pub fn true_pose(&self) -> Pose {
        Pose {
            position_ned_m: self.vehicle.position_ned_m,
            ned_from_body: self.vehicle.ned_from_body,
            velocity_ned_m_s: self.vehicle.velocity_ned_m_s,
            body_rates_rad_s: self.vehicle.body_rates_rad_s,
            joints: self.gimbal.angles,
            gimbal_roll_rad: self.gimbal_roll_rad,
            joint_rates_rad_s: (self.gimbal.rates.yaw_rad_s, self.gimbal.rates.tilt_rad_s),
        }
    }

    /// The joint angles that would put `point_ned_m` on the optical axis.
    pub fn joints_toward(&self, point_ned_m: &Vector3<f64>) -> GimbalJoints {
        let mount = &self.config.mount;
        let camera =
            self.vehicle.position_ned_m + self.vehicle.ned_from_body * mount.lever_arm_in_body_m;
        let in_base = mount.body_from_base.inverse()
            * (self.vehicle.ned_from_body.inverse() * (point_ned_m - camera));
        GimbalJoints {
            yaw_rad: in_base.y.atan2(in_base.x),
            tilt_rad: in_base.xy().norm().atan2(in_base.z),
        }
    }

    /// The joints toward the true target now.
    pub fn joints_toward_target(&self) -> GimbalJoints {
        self.joints_toward(&self.config.target.motion.at(self.t_s).0)
    }

    /// The autopilot's estimate of the vehicle now, and how long it takes to arrive.
    pub fn read_state(&mut self) -> (StateReading, f64) {
        let sensors = &self.config.sensors;
        let reading = sensors.read(
            &self.vehicle,
            &self.biases,
            self.config.ground_down_m,
            self.t_s,
            &mut self.sensor_rng,
        );
        (reading, sensors.delay_s(&mut self.sensor_rng))
    }

    /// The gimbal's encoders now, and how long the reading takes to arrive.
    pub fn read_gimbal(&mut self) -> (GimbalReading, f64) {
        let joints = self
            .config
            .gimbal
            .measure(&self.gimbal, &mut self.sensor_rng);
        (
            GimbalReading {
                measured_at_s: self.t_s,
                joints,
                roll_rad: self.gimbal_roll_rad,
                rates: self.gimbal.rates,
            },
            self.config.sensors.delay_s(&mut self.sensor_rng),
        )
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::target::{Appearance, TargetMotion};

    pub(crate) fn config() -> WorldConfig {
        WorldConfig {
            start_ned_m: Vector3::new(0.0, 0.0, -20.0),
            start_yaw_rad: 0.0,
            vehicle: VehicleModel::default(),
            gimbal: ServoModel::default(),
            gimbal_start: GimbalJoints::default(),
            mount: Mount::default(),
            target: Target {
                motion: TargetMotion::ConstantVelocity {
                    start_ned_m: Vector3::new(30.0, 0.0, 0.0),
                    velocity_ned_m_s: Vector3::new(0.0, 2.0, 0.0),
                },
                appearance: Appearance {
                    size_m: [1.5, 1.0],
                    colour_bgr: [0, 0, 255],
                },
            },
            distractors: Vec::new(),
            payload_drag: Drag::Linear { k_per_s: 0.05 },
            wind: WindModel::default(),
            sensors: SensorModel::default(),
            ground_down_m: 0.0,
        }
    }

    #[test]
    fn reading_sensors_does_not_change_the_trajectory() {
        let commands = Commands {
            setpoint: Setpoint::Velocity {
                velocity_ned_m_s: Vector3::new(3.0, 0.0, 0.0),
                yaw_rad: None,
            },
            gimbal_rates: Rates {
                yaw_rad_s: 0.1,
                tilt_rad_s: 0.2,
            },
            gimbal_roll_rad: 0.0,
        };
        let mut quiet = World::new(config(), 5);
        let mut busy = World::new(config(), 5);
        for k in 0..500 {
            quiet.step(0.01, &commands);
            busy.step(0.01, &commands);
            if k % 3 == 0 {
                busy.read_state();
                busy.read_gimbal();
            }
        }
        assert_eq!(quiet.truth(), busy.truth());
    }

    #[test]
    fn the_look_at_joints_put_the_point_on_the_optical_axis() {
        let mut world = World::new(config(), 6);
        let commands = Commands {
            setpoint: Setpoint::Velocity {
                velocity_ned_m_s: Vector3::new(4.0, 1.0, 0.0),
                yaw_rad: Some(0.7),
            },
            gimbal_rates: Rates::default(),
            gimbal_roll_rad: 0.0,
        };
        for _ in 0..200 {
            world.step(0.01, &commands);
        }
        let point = Vector3::new(12.0, -5.0, 0.0);
        world.gimbal.angles = world.joints_toward(&point);
        let geolocator = trackdrop_geometry::Geolocator {
            camera: trackdrop_geometry::CameraModel::ideal(500.0, 640, 480).unwrap(),
            mount: Mount::default(),
            ground: trackdrop_geometry::ground::Ground::Flat { down_m: 0.0 },
            horizon_margin_rad: 0.01,
        };
        let pixel = geolocator.pixel_of(&point, &world.true_pose()).unwrap();
        assert!(
            (pixel - nalgebra::Vector2::new(320.0, 240.0)).norm() < 1e-6,
            "{pixel}"
        );
    }
}
