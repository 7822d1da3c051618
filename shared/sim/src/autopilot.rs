//! The autopilot's behaviour, without its protocol: flight modes, arming, takeoff, guided
//! setpoints that time out, gimbal angle or rate targets, and the gripper. The sim service puts
//! MAVLink in front of it; the fast runner drives it directly.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trackdrop_control::Rates;
use trackdrop_geometry::GimbalJoints;

use crate::mount::{Mount, MountInput, MountKind};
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
/// ArduCopter's WP_YAW_BEHAVIOR default (2, LOOK_AT_NEXT_WP) turns the nose along the desired
/// horizontal velocity once it is above 5% of WPNAV_SPEED (10 m/s by default)
/// (`AC_PosControl::calculate_yaw_and_rate_yaw`, used by `ArduCopter/autoyaw.cpp`).
const LOOK_AT_NEXT_WP_MIN_SPEED_M_S: f64 = 0.5;

pub struct Autopilot {
    mode: FlightMode,
    armed: bool,
    guided: Option<(Setpoint, f64)>,
    hold_at: Option<Vector3<f64>>,
    gimbal: GimbalTarget,
    mount: Mount,
    mission_started_at_s: f64,
    /// The heading GUIDED holds while setpoints give none and the vehicle is slow.
    guided_yaw_rad: Option<f64>,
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
            mount: Mount::new(MountKind::default()),
            mission_started_at_s: 0.0,
            guided_yaw_rad: None,
            gripper_delay_s: 0.0,
            release_at_s: None,
        }
    }

    /// A mount controller of `kind` instead of the rate servo.
    pub fn with_mount(self, kind: MountKind) -> Self {
        Self {
            mount: Mount::new(kind),
            ..self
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
        self.guided_yaw_rad = None;
        self.mode = mode;
    }

    pub fn arm(&mut self, arm: bool) {
        self.armed = arm;
    }

    pub fn airborne(world: &World) -> bool {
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

    /// The gripper's servo is at its release position: from the command on, as ArduPilot's
    /// (`AP_Gripper_Servo::release`), while the jaw takes its delay to let go.
    pub fn gripper_open(&self, world: &World) -> bool {
        self.release_at_s.is_some() || !matches!(world.payload(), crate::payload::Payload::Carried)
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

    /// A guided setpoint with the heading ArduCopter gives it: its own yaw if it has one, else
    /// along the desired horizontal velocity when that is fast enough, else the heading held.
    fn look_at_next_wp(&mut self, setpoint: Setpoint, world: &World) -> Setpoint {
        let vehicle = world.vehicle();
        let desired = world
            .config()
            .vehicle
            .desired_velocity(vehicle, &setpoint)
            .xy();
        let yaw = match setpoint.yaw_rad() {
            Some(yaw) => yaw,
            None if desired.norm() > LOOK_AT_NEXT_WP_MIN_SPEED_M_S => desired.y.atan2(desired.x),
            None => self.guided_yaw_rad.unwrap_or(vehicle.yaw_rad),
        };
        self.guided_yaw_rad = Some(yaw);
        setpoint.with_yaw(yaw)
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
                    Some((setpoint, _)) => self.look_at_next_wp(setpoint, world),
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
        let input = match self.gimbal {
            GimbalTarget::Script => {
                MountInput::Rates(script.command(now, current, world.joints_toward_target()))
            }
            GimbalTarget::Rates(rates) => MountInput::Rates(rates),
            GimbalTarget::Angles(joints) => MountInput::Angles(joints),
        };
        let drive = self
            .mount
            .drive(input, current, &world.vehicle().ned_from_body, now);
        Commands {
            setpoint,
            gimbal_rates: drive.rates,
            gimbal_roll_rad: drive.roll_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::tests::config;

    /// Flies `setpoint` in GUIDED for `seconds`, renewing it as a companion would, and returns
    /// the heading reached.
    fn heading_after(setpoint: Setpoint, seconds: f64) -> f64 {
        let mut world = World::new(config(), 1);
        let mut autopilot = Autopilot::new(true);
        autopilot.set_mode(FlightMode::Guided, &world);
        let (mission, script) = (Mission::default(), GimbalScript::default());
        let dt = 0.01;
        for k in 0..(seconds / dt) as usize {
            if k % 10 == 0 {
                autopilot.guide(setpoint, &world).unwrap();
            }
            let commands = autopilot.commands(&world, &mission, &script);
            world.step(dt, &commands);
        }
        world.vehicle().yaw_rad
    }

    #[test]
    fn guided_without_a_yaw_turns_the_nose_along_the_velocity_as_arducopter_does() {
        let north_east = Vector3::new(2.0, 2.0, 0.0);
        let along = heading_after(
            Setpoint::Velocity {
                velocity_ned_m_s: north_east,
                yaw_rad: None,
            },
            3.0,
        );
        assert!(
            (along - std::f64::consts::FRAC_PI_4).abs() < 0.02,
            "{along}"
        );
        // Below 0.5 m/s the heading stays.
        let slow = heading_after(
            Setpoint::Velocity {
                velocity_ned_m_s: Vector3::new(0.2, 0.3, 0.0),
                yaw_rad: None,
            },
            3.0,
        );
        assert!(slow.abs() < 1e-9, "{slow}");
        // A yaw in the setpoint is flown as it is.
        let held = heading_after(
            Setpoint::Velocity {
                velocity_ned_m_s: north_east,
                yaw_rad: Some(-0.3),
            },
            3.0,
        );
        assert!((held + 0.3).abs() < 1e-6, "{held}");
    }
}
