//! The autopilot's behaviour, without its protocol: flight modes, arming, takeoff, guided
//! setpoints that time out, gimbal angle or rate targets, and the gripper. The sim service puts
//! MAVLink in front of it; the fast runner drives it directly.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trackdrop_control::Rates;
use trackdrop_geometry::frames::wrap_pi;
use trackdrop_geometry::GimbalJoints;

use crate::script::{GimbalScript, Mission};
use crate::vehicle::Setpoint;
use crate::world::{Commands, World};

/// ArduCopter's flight modes that the simulator plays (custom_mode numbers in MAVLink).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlightMode {
    Stabilize,
    Auto,
    Guided,
    Loiter,
    Land,
}

/// What the gimbal manager was last asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GimbalTarget {
    /// The scenario's gimbal script (until someone takes control).
    Script,
    Rates(Rates),
    Angles(GimbalJoints),
}

/// Why the autopilot refused a request; the MAVLink side turns these into COMMAND_ACK results.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("not armed")]
    NotArmed,
    #[error("mode does not accept this")]
    WrongMode,
    #[error("already airborne")]
    Airborne,
    #[error("payload already released")]
    AlreadyReleased,
    #[error("value out of range")]
    OutOfRange,
}

/// ArduPilot stops a guided velocity that is not renewed within this time.
const GUIDED_VELOCITY_TIMEOUT_S: f64 = 3.0;
/// How quickly the gimbal turns toward an angle target.
const ANGLE_GAIN_PER_S: f64 = 4.0;

pub struct Autopilot {
    mode: FlightMode,
    armed: bool,
    guided: Option<(Setpoint, f64)>,
    hold_at: Option<Vector3<f64>>,
    gimbal: GimbalTarget,
    mission_started_at_s: f64,
    /// From the release command to the payload leaving the hook (the gripper's travel).
    gripper_delay_s: f64,
    release_at_s: Option<f64>,
}

impl Autopilot {
    /// Airborne in AUTO when the scenario starts in the air, else disarmed on the ground.
    pub fn new(airborne: bool) -> Self {
        Self {
            mode: if airborne {
                FlightMode::Auto
            } else {
                FlightMode::Stabilize
            },
            armed: airborne,
            guided: None,
            hold_at: None,
            gimbal: GimbalTarget::Script,
            mission_started_at_s: 0.0,
            gripper_delay_s: 0.0,
            release_at_s: None,
        }
    }

    /// A gripper that lets go `delay_s` after the command (a servo's travel), not at once.
    pub fn with_gripper_delay(self, delay_s: f64) -> Self {
        Self {
            gripper_delay_s: delay_s,
            ..self
        }
    }

    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn set_mode(&mut self, mode: FlightMode, world: &World) {
        if mode == FlightMode::Auto && self.mode != FlightMode::Auto {
            self.mission_started_at_s = world.time_s();
        }
        self.hold_at = Some(world.vehicle().position_ned_m);
        self.guided = None;
        self.mode = mode;
    }

    pub fn arm(&mut self, arm: bool) {
        self.armed = arm;
    }

    fn airborne(world: &World) -> bool {
        world.config().ground_down_m - world.vehicle().position_ned_m.z > 0.5
    }

    /// MAV_CMD_NAV_TAKEOFF: climb to `height_m` above the ground, in GUIDED.
    pub fn takeoff(&mut self, height_m: f64, world: &World) -> Result<(), Refusal> {
        if !self.armed {
            return Err(Refusal::NotArmed);
        }
        if self.mode != FlightMode::Guided {
            return Err(Refusal::WrongMode);
        }
        if Self::airborne(world) {
            return Err(Refusal::Airborne);
        }
        if !(1.0..=500.0).contains(&height_m) {
            return Err(Refusal::OutOfRange);
        }
        let mut above = world.vehicle().position_ned_m;
        above.z = world.config().ground_down_m - height_m;
        self.guided = Some((
            Setpoint::Position {
                position_ned_m: above,
                yaw_rad: None,
            },
            world.time_s(),
        ));
        Ok(())
    }

    /// SET_POSITION_TARGET_*: only in GUIDED and armed, as ArduPilot.
    pub fn guide(&mut self, setpoint: Setpoint, world: &World) -> Result<(), Refusal> {
        if self.mode != FlightMode::Guided {
            return Err(Refusal::WrongMode);
        }
        if !self.armed {
            return Err(Refusal::NotArmed);
        }
        self.guided = Some((setpoint, world.time_s()));
        Ok(())
    }

    pub fn point_gimbal(&mut self, target: GimbalTarget) {
        self.gimbal = target;
    }

    /// MAV_CMD_DO_GRIPPER release (or the servo that does it): the gripper starts to open and
    /// lets go after its delay ([`Autopilot::actuate`]).
    pub fn release(&mut self, world: &mut World) -> Result<(), Refusal> {
        let carried = matches!(world.payload(), crate::payload::Payload::Carried);
        if !carried || self.release_at_s.is_some() {
            return Err(Refusal::AlreadyReleased);
        }
        self.release_at_s = Some(world.time_s() + self.gripper_delay_s);
        self.actuate(world);
        Ok(())
    }

    /// Lets the payload go once the gripper has opened; call it after every step.
    pub fn actuate(&mut self, world: &mut World) {
        if self
            .release_at_s
            .is_some_and(|at| world.time_s() + 1e-9 >= at)
        {
            self.release_at_s = None;
            world.release();
        }
    }

    fn hold(&self, world: &World) -> Setpoint {
        Setpoint::Position {
            position_ned_m: self.hold_at.unwrap_or(world.vehicle().position_ned_m),
            yaw_rad: None,
        }
    }

    /// The world's commands now.
    pub fn commands(
        &mut self,
        world: &World,
        mission: &Mission,
        script: &GimbalScript,
    ) -> Commands {
        let now = world.time_s();
        let setpoint = if !self.armed {
            Setpoint::Velocity {
                velocity_ned_m_s: Vector3::new(
                    0.0,
                    0.0,
                    if Self::airborne(world) { 1.0 } else { 0.0 },
                ),
                yaw_rad: None,
            }
        } else {
            match self.mode {
                FlightMode::Auto => mission.setpoint_at(now - self.mission_started_at_s),
                FlightMode::Guided => match self.guided {
                    Some((Setpoint::Velocity { .. }, at))
                        if now - at > GUIDED_VELOCITY_TIMEOUT_S =>
                    {
                        self.guided = None;
                        self.hold_at = Some(world.vehicle().position_ned_m);
                        self.hold(world)
                    }
                    Some((setpoint, _)) => setpoint,
                    None => self.hold(world),
                },
                FlightMode::Stabilize | FlightMode::Loiter => self.hold(world),
                FlightMode::Land => Setpoint::Velocity {
                    velocity_ned_m_s: Vector3::new(0.0, 0.0, 0.5),
                    yaw_rad: None,
                },
            }
        };
        let current = world.truth().gimbal.angles;
        let gimbal_rates = match self.gimbal {
            GimbalTarget::Script => script.command(now, current, world.joints_toward_target()),
            GimbalTarget::Rates(rates) => rates,
            GimbalTarget::Angles(joints) => Rates {
                yaw_rad_s: ANGLE_GAIN_PER_S * wrap_pi(joints.yaw_rad - current.yaw_rad),
                tilt_rad_s: ANGLE_GAIN_PER_S * (joints.tilt_rad - current.tilt_rad),
            },
        };
        Commands {
            setpoint,
            gimbal_rates,
        }
    }
}
