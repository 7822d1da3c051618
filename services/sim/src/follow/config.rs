//! How the world follows an external autopilot: the connection, the streams' rate, how long to
//! wait for the truth, which air the payload falls through, when the scene starts, the gripper.

use serde::{Deserialize, Serialize};
use trackdrop_runtime::{require, require_positive, Invalid};

use super::gripper::GripperOutput;

/// Which air the payload falls through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindSource {
    /// The autopilot's simulated wind (its mean; its turbulence is not reproduced).
    #[default]
    Autopilot,
    /// The scenario's, and a refusal when the autopilot's differs by more than 0.5 m/s.
    Scenario,
}

/// `[external]`: the autopilot whose vehicle the world follows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExternalConfig {
    /// A MAVLink connection string: ArduPilot SITL's SERIAL1 (TCP 5762 by SITL's defaults) by
    /// default, as the bridge holds SERIAL0 and SITL serves one client per port.
    pub connection: String,
    pub gripper: GripperOutput,
    pub wind: WindSource,
    /// The truth streams' rate.
    pub rate_hz: f64,
    /// SIM_STATE asked for and not come this long: follow the estimate instead.
    pub truth_wait_s: f64,
    /// The scene's clock (its targets' motion) starts when the vehicle first climbs above this
    /// height over the EKF origin, so that a scenario plays the same beside an autopilot that
    /// takes off when its operator says; the targets wait at their start until then. None:
    /// at once.
    pub scene_starts_at_height_m: Option<f64>,
}

impl Default for ExternalConfig {
    fn default() -> Self {
        Self {
            connection: "tcpout:127.0.0.1:5762".into(),
            gripper: GripperOutput::default(),
            wind: WindSource::default(),
            rate_hz: 50.0,
            truth_wait_s: 3.0,
            scene_starts_at_height_m: None,
        }
    }
}

impl ExternalConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        self.gripper.validate().map_err(|e| e.within("gripper"))?;
        require(
            (50.0..=400.0).contains(&self.rate_hz),
            "rate_hz",
            self.rate_hz,
            "is outside 50..400 (the gripper's instant and the pose between frames are only as \
             good as it)",
        )?;
        require_positive(&[("truth_wait_s", self.truth_wait_s)])?;
        match self.scene_starts_at_height_m {
            Some(h) => require_positive(&[("scene_starts_at_height_m", h)]),
            None => Ok(()),
        }
    }
}
