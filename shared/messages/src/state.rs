//! Platform state from the autopilot bridge: the UAV and the gimbal.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, Header, Name};

/// Where `UavState::height_above_ground_m` comes from; the paper notes that altitude is the
/// least accurate input, so consumers may weigh it by source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum AltitudeSource {
    #[default]
    Unknown,
    Gps,
    Barometer,
    Rangefinder,
    /// The autopilot's own fused estimate.
    Fused,
}

/// The vehicle's state, in local NED at the home point and in WGS84.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct UavState {
    pub header: Header,
    pub position_ned_m: [f64; 3],
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// Above mean sea level.
    pub altitude_amsl_m: f64,
    pub height_above_ground_m: f64,
    pub altitude_source: AltitudeSource,
    pub velocity_ned_m_s: [f64; 3],
    /// Attitude as the quaternion `ned_from_body` (w, x, y, z); body axes are FRD.
    pub ned_from_body_wxyz: [f64; 4],
    /// Body rates about the FRD axes (p, q, r); q is the paper's pitch rate w_p.
    pub body_rates_rad_s: [f64; 3],
}

/// Gimbal joint angles under trackdrop's convention: yaw about the base z-axis (positive turns
/// right, seen from above), tilt from nadir (0 looks straight down, positive raises the axis
/// toward the nose), and a roll joint about the optical axis, innermost (0 on a two-axis
/// gimbal; a servo mount that levels roll reports it).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct GimbalState {
    pub header: Header,
    pub yaw_rad: f64,
    pub tilt_rad: f64,
    pub roll_rad: f64,
    pub yaw_rate_rad_s: f64,
    pub tilt_rate_rad_s: f64,
}

/// Which autopilot the bridge talks to, as it identified it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum AutopilotKind {
    /// No heartbeat yet, or one from an autopilot whose conventions are not known.
    #[default]
    Unknown,
    ArduCopter,
    ArduPlane,
    ArduRover,
    Px4,
}

/// On the ground or in the air, as the autopilot judges it (EXTENDED_SYS_STATE).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum LandedState {
    /// Not reported (the stream was refused or has not come yet).
    #[default]
    Unknown,
    OnGround,
    InAir,
    TakingOff,
    Landing,
}

/// The GNSS receiver's fix (GPS_RAW_INT's `fix_type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum GpsFix {
    /// Not reported.
    #[default]
    Unknown,
    NoGps,
    NoFix,
    Fix2d,
    Fix3d,
    Dgps,
    RtkFloat,
    RtkFixed,
    Static,
    Ppp,
}

/// A point in WGS84 that the autopilot may not have yet.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct GeoPoint {
    /// False until the autopilot reported it; the coordinates are 0 until then.
    pub known: bool,
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    pub altitude_amsl_m: f64,
}

/// The flight battery; NaN for what the autopilot does not know.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Battery {
    pub voltage_v: f64,
    pub current_a: f64,
    pub remaining_pct: f64,
    pub consumed_mah: f64,
}

/// What the autopilot says of the vehicle (HEARTBEAT, SYS_STATUS, BATTERY_STATUS, GPS_RAW_INT,
/// EXTENDED_SYS_STATE, GPS_GLOBAL_ORIGIN, HOME_POSITION), and whether the bridge is flying it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct VehicleStatus {
    pub header: Header,
    pub autopilot: AutopilotKind,
    pub armed: bool,
    /// The autopilot's own mode number, and its name ("?" for a number it does not have).
    pub custom_mode: u32,
    pub mode: Name,
    /// The vehicle is in its autopilot's guided mode.
    pub guided: bool,
    /// The planner's guidance is reaching the vehicle.
    pub engaged: bool,
    /// When (companion clock) the pilot or a ground station last switched the vehicle out of
    /// the bridge's hands during an engagement; 0: never. A newer value ends the engagement.
    pub pilot_override_ns: u64,
    /// The mode it was switched to then.
    pub override_mode: Name,
    pub landed: LandedState,
    pub gps_fix: GpsFix,
    /// Satellites in use; 255 when not reported.
    pub satellites: u8,
    pub battery: Battery,
    /// Where the autopilot's local NED frame (and so every `position_ned_m`) is anchored.
    pub ekf_origin: GeoPoint,
    pub home: GeoPoint,
}

impl_message!(UavState, GimbalState, VehicleStatus);
