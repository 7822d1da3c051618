//! Ground truth from the simulator. Only evaluation and tests read it; a pipeline service that
//! subscribed to it would be cheating. The gateway's default routes leave it on the vehicle; a
//! SIL deploy may route it to the ground to show the truth next to the estimate.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, Header};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum PayloadPhase {
    #[default]
    Carried,
    Falling,
    Landed,
}

/// The true world at `header.stamp_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct SimTruth {
    pub header: Header,
    pub target_ned_m: [f64; 3],
    pub target_velocity_ned_m_s: [f64; 3],
    pub uav_position_ned_m: [f64; 3],
    pub uav_velocity_ned_m_s: [f64; 3],
    pub uav_ned_from_body_wxyz: [f64; 4],
    pub gimbal_yaw_rad: f64,
    pub gimbal_tilt_rad: f64,
    pub wind_ned_m_s: [f64; 3],
    pub payload: PayloadPhase,
    /// Where the payload is (carried: where the UAV is; landed: the impact point).
    pub payload_ned_m: [f64; 3],
    /// Once landed: the target's position at the impact time and the horizontal miss.
    pub target_at_impact_ned_m: [f64; 3],
    pub miss_m: f64,
    pub released_at_ns: u64,
    pub impact_at_ns: u64,
}

impl_message!(SimTruth);
