//! Which autopilot is on the other end, and the conventions of that autopilot that the bridge
//! relies on: the number of its guided mode, the names of its modes, and how its mount reports
//! its angles and takes rates. Everything here is read from the autopilot's own source, cited
//! per item; nothing is taken from our simulator.

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavModeFlag, MavType};
use serde::{Deserialize, Serialize};
use trackdrop_messages::AutopilotKind;

/// An autopilot whose conventions the bridge knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    ArduCopter,
    ArduPlane,
    ArduRover,
    Px4,
}

/// A HEARTBEAT from an autopilot whose conventions are not implemented.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("no conventions known for autopilot {autopilot:?} on a {mavtype:?}: set `autopilot` in the bridge's config if it is one of ours")]
pub struct UnknownAutopilot {
    pub autopilot: MavAutopilot,
    pub mavtype: MavType,
}

/// Where a gimbal's reported quaternion is referenced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GimbalAttitude {
    /// The joint angles relative to the vehicle's body, whatever the status's flags say
    /// (ArduPilot's mounts, the simulator's gimbal).
    Joints,
    /// Pitch and roll from the horizon (earth frame), yaw relative to the vehicle, as Gimbal
    /// Protocol v2 reads the lock flags; the joints follow from the vehicle's attitude.
    Earth,
}

/// How a mount takes a commanded pitch rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PitchRateFrame {
    /// As the joint's rate: the mount does nothing of its own about the vehicle's motion (the
    /// simulator's rate-servo gimbal).
    Joint,
    /// As the earth-frame pitch rate of a mount that levels roll and pitch itself against the
    /// vehicle's lean (ArduPilot); the bridge adds the lean's rate to the joint rate it wants,
    /// so that the mount's stabilisation takes it out again and the base is not compensated
    /// twice.
    Earth,
}

/// How the gimbal manager takes rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RateMessage {
    /// GIMBAL_MANAGER_SET_PITCHYAW (ArduPilot's `AP_Mount::handle_gimbal_manager_set_pitchyaw`).
    PitchYaw,
    /// GIMBAL_MANAGER_SET_ATTITUDE with a NaN quaternion and the rates in rad/s: PX4 v1.15
    /// has no receiver for SET_PITCHYAW, and its MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW takes the
    /// deg/s rates as rad/s (`src/modules/gimbal/input_mavlink.cpp`,
    /// `InputMavlinkGimbalV2::_process_set_attitude` and `_process_command`).
    SetAttitude,
}

/// Who takes the gimbal manager's primary control in MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PrimaryControl {
    /// -2, "the sender" (ArduPilot, `AP_Mount_Backend::handle_command_do_gimbal_manager_configure`).
    Sender,
    /// The companion's own system and component ids: PX4 reads -2 as itself
    /// (`InputMavlinkGimbalV2::_process_command`).
    OwnIds,
}

/// A mount's conventions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MountConventions {
    pub attitude: GimbalAttitude,
    pub pitch_rate: PitchRateFrame,
    /// The status's angular velocities are measured rates (or NaN for unknown); false: they
    /// are always 0 and the rates come from successive angles.
    pub reports_rates: bool,
    pub rate_message: RateMessage,
    pub primary: PrimaryControl,
}

/// ArduPilot's mount library is shared by every vehicle.
/// - `libraries/AP_Mount/AP_Mount_Backend.cpp`, `send_gimbal_device_attitude_status`: the
///   quaternion is the backend's `get_attitude_quaternion`, which for the servo mount
///   (`AP_Mount_Servo.cpp`) is built from `_angle_bf_output_rad`, the body-frame servo angles,
///   while the flags say roll and pitch lock (44 = ROLL_LOCK | PITCH_LOCK |
///   YAW_IN_VEHICLE_FRAME); angular velocities and `delta_yaw` go out as NaN (unknown).
/// - `AP_Mount_Backend.cpp`, `set_rate_target` / `update_angle_target_from_rate`: a pitch
///   rate moves an earth-frame pitch target; `AP_Mount_Servo.cpp`, `update_angle_outputs`
///   subtracts the vehicle's roll and pitch, rotated to the mount's yaw, from it.
const ARDUPILOT_MOUNT: MountConventions = MountConventions {
    attitude: GimbalAttitude::Joints,
    pitch_rate: PitchRateFrame::Earth,
    reports_rates: true,
    rate_message: RateMessage::PitchYaw,
    primary: PrimaryControl::Sender,
};

/// PX4 v1.15.4's gimbal (`MNT_MODE_IN 4`, gimbal protocol v2, output to its own servos):
/// - `src/modules/gimbal/output_rc.cpp`, `OutputRC::_stream_device_attitude_status`: the
///   quaternion is the servo angles (yaw relative to the vehicle), flags 30 whatever the
///   frame, and the angular velocities 0.
/// - Without `MNT_DO_STAB` the output follows the integrated rate targets as they are
///   (`output.cpp`, `OutputBase::_calculate_angle_output`): a pitch rate is the joint's.
const PX4_MOUNT: MountConventions = MountConventions {
    attitude: GimbalAttitude::Joints,
    pitch_rate: PitchRateFrame::Joint,
    reports_rates: false,
    rate_message: RateMessage::SetAttitude,
    primary: PrimaryControl::OwnIds,
};

/// PX4's custom mode: the main mode in the third byte, the sub mode in the fourth
/// (`src/modules/commander/px4_custom_mode.h`, `union px4_custom_mode`).
pub const fn px4_mode(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

/// PX4_CUSTOM_MAIN_MODE_* and PX4_CUSTOM_SUB_MODE_AUTO_* (`px4_custom_mode.h`).
const PX4_MODES: [(u32, &str); 15] = [
    (px4_mode(1, 0), "MANUAL"),
    (px4_mode(2, 0), "ALTCTL"),
    (px4_mode(3, 0), "POSCTL"),
    (px4_mode(4, 1), "AUTO.READY"),
    (px4_mode(4, 2), "AUTO.TAKEOFF"),
    (px4_mode(4, 3), "AUTO.LOITER"),
    (px4_mode(4, 4), "AUTO.MISSION"),
    (px4_mode(4, 5), "AUTO.RTL"),
    (px4_mode(4, 6), "AUTO.LAND"),
    (px4_mode(4, 8), "AUTO.FOLLOW_TARGET"),
    (px4_mode(4, 9), "AUTO.PRECLAND"),
    (px4_mode(5, 0), "ACRO"),
    (px4_mode(6, 0), "OFFBOARD"),
    (px4_mode(7, 0), "STABILIZED"),
    (px4_mode(3, 1), "POSCTL.ORBIT"),
];

/// What the bridge's config may say instead of what the HEARTBEAT and the autopilot's
/// conventions would: each `None` is the detected autopilot's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Overrides {
    pub autopilot: Option<Autopilot>,
    pub gimbal_attitude: Option<GimbalAttitude>,
    pub gimbal_pitch_rate: Option<PitchRateFrame>,
}

impl Overrides {
    /// The mount's conventions with these overrides over `autopilot`'s; `None` while a
    /// convention is neither overridden nor known from the autopilot.
    pub fn mount(&self, autopilot: Option<Autopilot>) -> Option<MountConventions> {
        let known = self.autopilot.or(autopilot).map(Autopilot::mount);
        Some(MountConventions {
            attitude: self.gimbal_attitude.or(known.map(|m| m.attitude))?,
            pitch_rate: self.gimbal_pitch_rate.or(known.map(|m| m.pitch_rate))?,
            ..known.unwrap_or(ARDUPILOT_MOUNT)
        })
    }
}

impl Autopilot {
    /// From a HEARTBEAT's `autopilot` and `type`, as ArduPilot fills them:
    /// `libraries/GCS_MAVLink/GCS_Common.cpp` (`send_heartbeat`, MAV_AUTOPILOT_ARDUPILOTMEGA)
    /// with each vehicle's `frame_type()` (`ArduCopter/GCS_Mavlink.cpp`,
    /// `ArduPlane/GCS_Mavlink.cpp`, `Rover/GCS_Mavlink.cpp`).
    pub fn detect(autopilot: MavAutopilot, mavtype: MavType) -> Result<Self, UnknownAutopilot> {
        use MavType as T;
        let unknown = UnknownAutopilot { autopilot, mavtype };
        // PX4's conventions are the same on every airframe (`HEARTBEAT.hpp`, MAV_AUTOPILOT_PX4).
        if autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 && mavtype != T::MAV_TYPE_GCS {
            return Ok(Autopilot::Px4);
        }
        if autopilot != MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA {
            return Err(unknown);
        }
        match mavtype {
            T::MAV_TYPE_QUADROTOR
            | T::MAV_TYPE_COAXIAL
            | T::MAV_TYPE_HELICOPTER
            | T::MAV_TYPE_HEXAROTOR
            | T::MAV_TYPE_OCTOROTOR
            | T::MAV_TYPE_TRICOPTER
            | T::MAV_TYPE_DECAROTOR
            | T::MAV_TYPE_DODECAROTOR => Ok(Autopilot::ArduCopter),
            T::MAV_TYPE_FIXED_WING
            | T::MAV_TYPE_VTOL_TAILSITTER_DUOROTOR
            | T::MAV_TYPE_VTOL_TAILSITTER_QUADROTOR
            | T::MAV_TYPE_VTOL_TILTROTOR
            | T::MAV_TYPE_VTOL_FIXEDROTOR
            | T::MAV_TYPE_VTOL_TAILSITTER
            | T::MAV_TYPE_VTOL_TILTWING => Ok(Autopilot::ArduPlane),
            T::MAV_TYPE_GROUND_ROVER | T::MAV_TYPE_SURFACE_BOAT => Ok(Autopilot::ArduRover),
            _ => Err(unknown),
        }
    }

    /// The modes by custom-mode number: `ArduCopter/mode.h`, `ArduPlane/mode.h` and
    /// `Rover/mode.h`, each `enum class Number`.
    fn modes(self) -> &'static [(u32, &'static str)] {
        match self {
            Autopilot::ArduCopter => &[
                (0, "STABILIZE"),
                (1, "ACRO"),
                (2, "ALT_HOLD"),
                (3, "AUTO"),
                (4, "GUIDED"),
                (5, "LOITER"),
                (6, "RTL"),
                (7, "CIRCLE"),
                (9, "LAND"),
                (11, "DRIFT"),
                (13, "SPORT"),
                (14, "FLIP"),
                (15, "AUTOTUNE"),
                (16, "POSHOLD"),
                (17, "BRAKE"),
                (18, "THROW"),
                (19, "AVOID_ADSB"),
                (20, "GUIDED_NOGPS"),
                (21, "SMART_RTL"),
                (22, "FLOWHOLD"),
                (23, "FOLLOW"),
                (24, "ZIGZAG"),
                (25, "SYSTEMID"),
                (26, "AUTOROTATE"),
                (27, "AUTO_RTL"),
                (28, "TURTLE"),
            ],
            Autopilot::ArduPlane => &[
                (0, "MANUAL"),
                (1, "CIRCLE"),
                (2, "STABILIZE"),
                (3, "TRAINING"),
                (4, "ACRO"),
                (5, "FBWA"),
                (6, "FBWB"),
                (7, "CRUISE"),
                (8, "AUTOTUNE"),
                (10, "AUTO"),
                (11, "RTL"),
                (12, "LOITER"),
                (13, "TAKEOFF"),
                (14, "AVOID_ADSB"),
                (15, "GUIDED"),
                (17, "QSTABILIZE"),
                (18, "QHOVER"),
                (19, "QLOITER"),
                (20, "QLAND"),
                (21, "QRTL"),
                (22, "QAUTOTUNE"),
                (23, "QACRO"),
                (24, "THERMAL"),
                (25, "LOITER_ALT_QLAND"),
                (26, "AUTOLAND"),
            ],
            Autopilot::ArduRover => &[
                (0, "MANUAL"),
                (1, "ACRO"),
                (3, "STEERING"),
                (4, "HOLD"),
                (5, "LOITER"),
                (6, "FOLLOW"),
                (7, "SIMPLE"),
                (8, "DOCK"),
                (9, "CIRCLE"),
                (10, "AUTO"),
                (11, "RTL"),
                (12, "SMART_RTL"),
                (15, "GUIDED"),
                (16, "INITIALISING"),
            ],
            Autopilot::Px4 => &PX4_MODES,
        }
    }

    /// The custom mode that takes SET_POSITION_TARGET_* from a companion.
    pub fn guided_mode(self) -> u32 {
        match self {
            Autopilot::ArduCopter => 4,
            Autopilot::ArduPlane | Autopilot::ArduRover => 15,
            Autopilot::Px4 => px4_mode(6, 0),
        }
    }

    /// What asking for the guided mode is called in the log and the acknowledgements.
    pub fn guided_request(self) -> &'static str {
        match self {
            Autopilot::Px4 => "set OFFBOARD",
            _ => "set GUIDED",
        }
    }

    /// MAV_CMD_DO_SET_MODE's parameters for `custom_mode`: ArduPilot takes the number in
    /// param2 (`GCS_MAVLINK::handle_command_do_set_mode`, `GCS_Common.cpp`), PX4 the main mode
    /// in param2 and the sub mode in param3 (`Commander::handle_command`, DO_SET_MODE).
    pub fn set_mode_params(self, custom_mode: u32) -> [f32; 7] {
        let custom = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
        match self {
            Autopilot::Px4 => [
                custom,
                ((custom_mode >> 16) & 0xFF) as f32,
                (custom_mode >> 24) as f32,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            _ => [custom, custom_mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    /// How long setpoints must have streamed before the guided mode is asked for: PX4 refuses
    /// OFFBOARD without a recent setpoint (`offboardCheck.cpp`,
    /// `OffboardChecks::checkAndReport`, COM_OF_LOSS_T, 1 s) and was measured to take it after
    /// 1 s of them at 10 Hz; half a second more covers the link's jitter (the request may
    /// overtake the first setpoints on the way). ArduPilot needs none.
    pub fn guided_warmup_ns(self) -> u64 {
        match self {
            Autopilot::Px4 => 1_500_000_000,
            _ => 0,
        }
    }

    /// The number of the mode called `name` (as [`Autopilot::mode_name`] spells it).
    pub fn mode_number(self, name: &str) -> Option<u32> {
        self.modes()
            .iter()
            .find(|(_, n)| *n == name)
            .map(|(number, _)| *number)
    }

    /// The mode's name, as ArduPilot's GCSs show it; `None` for a number it does not have.
    pub fn mode_name(self, custom_mode: u32) -> Option<&'static str> {
        self.modes()
            .iter()
            .find(|(number, _)| *number == custom_mode)
            .map(|(_, name)| *name)
    }

    pub fn mount(self) -> MountConventions {
        match self {
            Autopilot::Px4 => PX4_MOUNT,
            _ => ARDUPILOT_MOUNT,
        }
    }

    /// As the bus names it.
    pub fn kind(self) -> AutopilotKind {
        match self {
            Autopilot::ArduCopter => AutopilotKind::ArduCopter,
            Autopilot::ArduPlane => AutopilotKind::ArduPlane,
            Autopilot::ArduRover => AutopilotKind::ArduRover,
            Autopilot::Px4 => AutopilotKind::Px4,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_arducopter_heartbeat_is_a_copter_whose_guided_mode_is_four() {
        let copter = Autopilot::detect(
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            MavType::MAV_TYPE_QUADROTOR,
        )
        .unwrap();
        assert_eq!(copter, Autopilot::ArduCopter);
        assert_eq!(copter.guided_mode(), 4);
        assert_eq!(copter.mode_name(5), Some("LOITER"));
        assert_eq!(copter.mode_name(6), Some("RTL"));
        assert_eq!(copter.mode_name(8), None);
    }

    #[test]
    fn the_guided_number_is_the_mode_named_guided_on_every_vehicle() {
        for autopilot in [
            Autopilot::ArduCopter,
            Autopilot::ArduPlane,
            Autopilot::ArduRover,
        ] {
            assert_eq!(autopilot.mode_name(autopilot.guided_mode()), Some("GUIDED"));
            assert_eq!(
                autopilot.mode_number("GUIDED"),
                Some(autopilot.guided_mode())
            );
        }
    }

    #[test]
    fn plane_and_rover_take_guidance_in_mode_fifteen() {
        for (mavtype, expected) in [
            (MavType::MAV_TYPE_FIXED_WING, Autopilot::ArduPlane),
            (MavType::MAV_TYPE_VTOL_TILTROTOR, Autopilot::ArduPlane),
            (MavType::MAV_TYPE_GROUND_ROVER, Autopilot::ArduRover),
            (MavType::MAV_TYPE_SURFACE_BOAT, Autopilot::ArduRover),
        ] {
            let found =
                Autopilot::detect(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, mavtype).unwrap();
            assert_eq!(found, expected);
            assert_eq!(found.guided_mode(), 15);
        }
    }

    #[test]
    fn a_configured_convention_wins_over_the_autopilots() {
        let none = Overrides::default();
        assert_eq!(none.mount(None), None);
        assert_eq!(
            none.mount(Some(Autopilot::ArduCopter)),
            Some(ARDUPILOT_MOUNT)
        );
        let joint_rates = Overrides {
            gimbal_pitch_rate: Some(PitchRateFrame::Joint),
            ..none
        };
        let mount = joint_rates.mount(Some(Autopilot::ArduCopter)).unwrap();
        assert_eq!(mount.pitch_rate, PitchRateFrame::Joint);
        assert_eq!(mount.attitude, GimbalAttitude::Joints);
        let everything = Overrides {
            gimbal_attitude: Some(GimbalAttitude::Earth),
            ..joint_rates
        };
        assert!(everything.mount(None).is_some());
    }

    #[test]
    fn another_autopilot_is_not_taken_for_ardupilot() {
        let paparazzi =
            Autopilot::detect(MavAutopilot::MAV_AUTOPILOT_PPZ, MavType::MAV_TYPE_QUADROTOR);
        assert!(paparazzi.is_err());
        let gimbal = Autopilot::detect(
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            MavType::MAV_TYPE_GIMBAL,
        );
        assert!(gimbal.is_err());
    }

    #[test]
    fn a_px4_heartbeat_is_px4_whose_offboard_is_main_6_and_whose_modes_pack_main_and_sub() {
        let px4 = Autopilot::detect(MavAutopilot::MAV_AUTOPILOT_PX4, MavType::MAV_TYPE_QUADROTOR)
            .unwrap();
        assert_eq!(px4, Autopilot::Px4);
        // As PX4 v1.15.4 SITL was measured to report them.
        assert_eq!(px4.mode_name(4 << 16 | 3 << 24), Some("AUTO.LOITER"));
        assert_eq!(px4.mode_name(4 << 16 | 2 << 24), Some("AUTO.TAKEOFF"));
        assert_eq!(px4.mode_name(4 << 16 | 6 << 24), Some("AUTO.LAND"));
        assert_eq!(px4.mode_name(3 << 16), Some("POSCTL"));
        assert_eq!(px4.guided_mode(), 6 << 16);
        assert_eq!(px4.mode_name(px4.guided_mode()), Some("OFFBOARD"));
        assert_eq!(px4.set_mode_params(px4.guided_mode())[..3], [1.0, 6.0, 0.0]);
        assert_eq!(
            px4.set_mode_params(px4.mode_number("AUTO.LOITER").unwrap())[..3],
            [1.0, 4.0, 3.0]
        );
        assert_eq!(Autopilot::ArduCopter.set_mode_params(4)[..2], [1.0, 4.0]);
        assert_eq!(px4.guided_request(), "set OFFBOARD");
        assert!(!px4.mount().reports_rates);
    }
}
