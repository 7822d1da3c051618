//! The autopilot bridge's config: the connection, the ids, the streams to ask for, whose
//! conventions apply, how to release, the command and link timings, and the link budget that
//! `--check` holds a serial link to.

use mavlink::dialects::ardupilotmega::{
    CAMERA_TRACKING_GEO_STATUS_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA, TIMESYNC_DATA,
};
use serde::{Deserialize, Serialize};
use trackdrop_config::{require, require_positive, Invalid, ServiceConfig};

use crate::engagement::EngagementConfig;
use crate::link_budget::{ardupilot_own_flows, Direction, Flow, LinkBudget};
use crate::outbound::ReleaseMethod;
use crate::profile::{Autopilot, GimbalAttitude, Overrides, PitchRateFrame};
use crate::streams::{MessageKind, StreamRates};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// `tcpout:HOST:PORT`, `udpin:ADDR:PORT`, `udpout:HOST:PORT` or `serial:DEVICE:BAUD`.
    pub connection: String,
    pub target_system: u8,
    pub target_component: u8,
    /// 0: every gimbal.
    pub gimbal_device_id: u8,
    /// Our own ids on the link (MAV_COMP_ID_ONBOARD_COMPUTER by default).
    pub system_id: u8,
    pub component_id: u8,
    /// What to ask the autopilot to send, and how often.
    pub streams: StreamRates,
    /// No heartbeat from the autopilot for this long: the link is lost, state goes stale.
    pub link_timeout_s: f64,
    pub reconnect_s: f64,
    /// Whose conventions apply; without it, the autopilot's heartbeat says.
    pub autopilot: Option<Autopilot>,
    /// How the mount's reported quaternion is referenced; without it, the autopilot's way.
    pub gimbal_attitude: Option<GimbalAttitude>,
    /// How the mount takes a pitch rate; without it, the autopilot's way.
    pub gimbal_pitch_rate: Option<PitchRateFrame>,
    pub release: ReleaseMethod,
    pub command_timeout_s: f64,
    pub command_retries: u32,
    /// How long a command answered IN_PROGRESS may take to its final answer.
    pub command_in_progress_s: f64,
    /// A release is sent, or sent again, only this long after the planner decided it: later,
    /// the payload would fall short of or beyond where the planner aimed (4 m/s closing makes
    /// 0.1 s 0.4 m), so a link that was down at the moment costs the drop, not the aim.
    pub release_valid_s: f64,
    /// Switch the autopilot to GUIDED when the planner starts sending guidance.
    pub guided_on_guidance: bool,
    /// Guidance silent this long ends an engagement (and, after a pilot's override, lets a
    /// new one begin).
    pub guidance_gap_s: f64,
    /// CAMERA_TRACKING_GEO_STATUS with the primary track to the GCS; 0 sends none.
    pub geo_status_rate_hz: f64,
    /// What the link budget counts of the bridge's own sends.
    pub link: LinkConfig,
}

/// The bridge forwards what the pipeline sends, at the pipeline's rates: the budget needs them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// The gimbal service commands once a camera frame.
    pub gimbal_command_hz: f64,
    /// The planner's rate.
    pub guidance_hz: f64,
    /// COMMAND_LONGs a second (mode requests, stream requests, their retries).
    pub commands_hz: f64,
    /// A serial link loaded past this share of its baud rate is refused by `--check`.
    pub max_load: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            gimbal_command_hz: 30.0,
            guidance_hz: 20.0,
            commands_hz: 2.0,
            max_load: 0.8,
        }
    }
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            connection: "tcpout:127.0.0.1:5760".into(),
            target_system: 1,
            target_component: 1,
            gimbal_device_id: 0,
            system_id: 1,
            component_id: 191,
            streams: StreamRates::default(),
            link_timeout_s: 2.0,
            reconnect_s: 0.5,
            autopilot: None,
            gimbal_attitude: None,
            gimbal_pitch_rate: None,
            release: ReleaseMethod::default(),
            command_timeout_s: 0.5,
            command_retries: 3,
            command_in_progress_s: 10.0,
            release_valid_s: 0.15,
            guided_on_guidance: true,
            guidance_gap_s: EngagementConfig::default().guidance_gap_ns as f64 * 1e-9,
            geo_status_rate_hz: 5.0,
            link: LinkConfig::default(),
        }
    }
}

impl BridgeConfig {
    /// What this config makes the link carry each way: ArduCopter's conventions and own
    /// traffic unless `autopilot` says otherwise (the bridge cannot know before its heartbeat).
    pub fn link_budget(&self) -> LinkBudget {
        let mount = self.autopilot.unwrap_or(Autopilot::ArduCopter).mount();
        let mut to_companion: Vec<Flow> = self
            .streams
            .streams()
            .iter()
            .map(|s| Flow::new(s.kind, s.rate_hz))
            .collect();
        to_companion.extend(ardupilot_own_flows(self.link.commands_hz));
        // The answers to our TIMESYNC a second.
        to_companion.push(Flow::new(MessageKind::of::<TIMESYNC_DATA>(), 1.0));
        let to_autopilot = vec![
            Flow::new(mount.rate_message.kind(), self.link.gimbal_command_hz),
            Flow::new(
                MessageKind::of::<SET_POSITION_TARGET_LOCAL_NED_DATA>(),
                self.link.guidance_hz,
            ),
            Flow::new(
                MessageKind::of::<CAMERA_TRACKING_GEO_STATUS_DATA>(),
                self.geo_status_rate_hz,
            ),
            Flow::new(MessageKind::of::<HEARTBEAT_DATA>(), 1.0),
            // Our TIMESYNC a second, and answers to the autopilot's.
            Flow::new(MessageKind::of::<TIMESYNC_DATA>(), 1.1),
            Flow::new(
                MessageKind::of::<COMMAND_LONG_DATA>(),
                self.link.commands_hz,
            ),
        ];
        LinkBudget {
            to_companion: Direction {
                flows: to_companion,
            },
            to_autopilot: Direction {
                flows: to_autopilot,
            },
        }
    }

    /// The baud rate of a `serial:DEVICE:BAUD` connection; `None` for a network link.
    fn serial_baud(&self) -> Result<Option<u32>, Invalid> {
        let Some(serial) = self.connection.strip_prefix("serial:") else {
            return Ok(None);
        };
        let baud = serial.rsplit_once(':').map(|(_, b)| b).unwrap_or_default();
        match baud.parse::<u32>() {
            Ok(b) if b > 0 => Ok(Some(b)),
            _ => Err(Invalid::new(
                "connection",
                format!("{:?}: a serial link is serial:DEVICE:BAUD", self.connection),
            )),
        }
    }

    pub fn overrides(&self) -> Overrides {
        Overrides {
            autopilot: self.autopilot,
            gimbal_attitude: self.gimbal_attitude,
            gimbal_pitch_rate: self.gimbal_pitch_rate,
        }
    }
}

impl ServiceConfig for BridgeConfig {
    fn validate(&self) -> Result<(), Invalid> {
        let prefixes = [
            "tcpout:",
            "tcpin:",
            "udpin:",
            "udpout:",
            "udpbcast:",
            "serial:",
        ];
        require(
            prefixes.iter().any(|p| self.connection.starts_with(p)),
            "connection",
            &self.connection,
            &format!("must start with one of {}", prefixes.join(", ")),
        )?;
        self.streams.validate().map_err(|e| e.within("streams"))?;
        let link = [
            ("link.gimbal_command_hz", self.link.gimbal_command_hz),
            ("link.guidance_hz", self.link.guidance_hz),
            ("link.commands_hz", self.link.commands_hz),
            ("link.max_load", self.link.max_load),
        ];
        require_positive(&link)?;
        if let Some(baud) = self.serial_baud()? {
            self.link_budget().check(baud, self.link.max_load)?;
        }
        let positive = [
            ("link_timeout_s", self.link_timeout_s),
            ("reconnect_s", self.reconnect_s),
            ("command_timeout_s", self.command_timeout_s),
            ("command_in_progress_s", self.command_in_progress_s),
            ("release_valid_s", self.release_valid_s),
            ("guidance_gap_s", self.guidance_gap_s),
        ];
        require_positive(&positive)?;
        require(
            (0.0..=50.0).contains(&self.geo_status_rate_hz),
            "geo_status_rate_hz",
            self.geo_status_rate_hz,
            "is outside 0..50",
        )
    }
}
