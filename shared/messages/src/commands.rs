//! Commands the pipeline gives: gimbal rates, guidance, the release plan and the release itself.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, Header};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum GimbalMode {
    /// No target: hold the current angles.
    #[default]
    Hold,
    /// Follow the primary track (paper 4, eqs 23-29).
    Track,
    /// Sweep a scan pattern to find a target.
    Search,
}

/// Joint rates for the gimbal, in trackdrop's convention (see `GimbalState`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct GimbalRateCommand {
    pub header: Header,
    pub mode: GimbalMode,
    pub yaw_rate_rad_s: f64,
    pub tilt_rate_rad_s: f64,
    /// The newest observation time (a frame's capture time) of the track this command follows;
    /// 0 when it follows none. Command stamp minus this is the frame-to-command latency.
    pub track_update_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum SetpointKind {
    /// Fly at `velocity_ned_m_s`.
    #[default]
    Velocity,
    /// Fly to `position_ned_m`, passing it at `velocity_ned_m_s` as feedforward.
    Position,
}

/// Approach guidance for the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct GuidanceSetpoint {
    pub header: Header,
    pub kind: SetpointKind,
    pub position_ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    pub yaw_rad: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum PlannerState {
    /// No confirmed target.
    #[default]
    Idle,
    /// Flying onto the release line of the target.
    Approaching,
    /// On the line, waiting for the release time and every condition.
    Armed,
    Released,
    /// Would release, but a condition is not met: see `refusal`.
    Refused,
}

/// Why the planner does not release. Every refusal names its reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum RefusalReason {
    #[default]
    None,
    NotAuthorized,
    AuthorizationExpired,
    Aborted,
    NoConfirmedTrack,
    TrackStale,
    HeightOutsideWindow,
    SpeedOutsideWindow,
    ImpactOutsideGeofence,
    DispersionTooLarge,
    UpstreamUnhealthy,
    AutopilotLinkLost,
    /// The pilot or a ground station took the vehicle out of guided during the engagement;
    /// nothing is released until the operator authorizes again.
    PilotOverride,
}

/// The planner's current solution of paper eq 3, published continuously.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct ReleasePlan {
    pub header: Header,
    pub track_id: u32,
    pub state: PlannerState,
    pub refusal: RefusalReason,
    /// Where the payload leaves and lands if released as planned; NaN while no release point
    /// is within the hit radius.
    pub release_point_ned_m: [f64; 3],
    pub predicted_impact_ned_m: [f64; 3],
    /// Distance between predicted impact and predicted target position at impact time.
    pub predicted_miss_m: f64,
    /// Negative once the release time has passed.
    pub time_to_release_s: f64,
    /// Radius that holds half of the predicted impacts.
    pub predicted_cep_m: f64,
}

/// The one message that opens the payload hook.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct ReleaseCommand {
    pub header: Header,
    pub track_id: u32,
    /// `header.seq` of the plan this release executes.
    pub plan_seq: u64,
    pub predicted_miss_m: f64,
    /// Nonce of the operator command that authorized it.
    pub authorization_nonce: u64,
}

impl_message!(
    GimbalRateCommand,
    GuidanceSetpoint,
    ReleasePlan,
    ReleaseCommand
);
