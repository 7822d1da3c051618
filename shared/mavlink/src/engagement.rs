//! The bridge's decisions about flying and pointing, pure: when to ask for the guided mode,
//! which heading to hold, when the pilot has taken over, and when to take and give back the
//! gimbal. Inputs and the time come in; messages and commands to send come out.
//!
//! - **Heading.** ArduCopter in GUIDED turns a setpoint without a yaw into WP_YAW_BEHAVIOR's
//!   (default 2: face the direction of travel above 5% of WPNAV_SPEED; `ArduCopter/autoyaw.cpp`,
//!   `AC_PosControl::calculate_yaw_and_rate_yaw`). The camera's lever arm and the planner's
//!   sums assume the heading stays, so the heading at the start of an engagement is sent as an
//!   absolute yaw (LOCAL_NED: radians from north, `GCS_MAVLink_Copter.cpp`,
//!   `handle_message_set_position_target_local_ned`; held at a yaw rate of 0,
//!   `ArduCopter/mode_guided.cpp`, `ModeGuided::set_yaw_state_rad`) unless the planner asks for
//!   another.
//! - **The pilot wins.** While guidance flows, any mode change the bridge did not ask for (a
//!   safety pilot's LOITER, a GCS's RTL) ends the engagement: nothing more is sent or asked
//!   for until the planner's guidance has paused for `guidance_gap_s` (the planner stops
//!   guiding when it sees the override, and starts again only after a new authorization).
//! - **The gimbal.** While the gimbal service tracks or searches, the bridge holds the gimbal
//!   manager's primary control (MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, param1 -2: the sender;
//!   `AP_Mount_Backend::handle_command_do_gimbal_manager_configure`); when it holds, the bridge
//!   stops the mount once (ArduPilot's rate targets never time out:
//!   `AP_Mount_Backend::update_angle_target_from_rate`), gives control back (param1 -3) and then
//!   sends nothing, so that a ground station can point the mount (every rate command would
//!   switch the mount back to MAVLINK_TARGETING: `AP_Mount_Backend::set_rate_target`).

use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage};
use trackdrop_messages::{GimbalMode, GimbalRateCommand, GuidanceSetpoint};

use crate::commands::CommandRequest;
use crate::gimbal::{mount_rates, rates_message, MountPose};
use crate::outbound::guidance;
use crate::profile::{Autopilot, MountConventions, PrimaryControl, RateMessage};
use crate::Target;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngagementConfig {
    /// Ask for the guided mode when guidance comes and the vehicle is in another.
    pub guided_on_guidance: bool,
    /// Guidance silent this long ends an engagement; the next setpoint starts another.
    pub guidance_gap_ns: u64,
    /// Between two requests for the guided mode.
    pub mode_request_interval_ns: u64,
    /// The bridge's own system and component ids, for an autopilot that wants them named as
    /// the gimbal's primary controller.
    pub own_ids: (u8, u8),
}

impl Default for EngagementConfig {
    fn default() -> Self {
        Self {
            guided_on_guidance: true,
            // Five planner periods at its slowest rate.
            guidance_gap_ns: 1_000_000_000,
            mode_request_interval_ns: 1_000_000_000,
            own_ids: (1, 191),
        }
    }
}

/// What the bridge should do.
#[derive(Debug, Clone, PartialEq)]
// A few per input, moved once into the link: boxing the message would only add an allocation.
#[allow(clippy::large_enum_variant)]
pub enum Action {
    /// Send this message now.
    Send(MavMessage),
    /// Send this command and wait for its COMMAND_ACK.
    Command(CommandRequest),
    /// The input was not sent on, and why (counted as a rejection).
    Refused(&'static str),
}

/// What the vehicle is to fly, and whether to ask for the guided mode first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steering {
    pub mode_request: Option<CommandRequest>,
    pub setpoint: GuidanceSetpoint,
}

/// The pilot (or a ground station) took the vehicle out of the bridge's hands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PilotOverride {
    /// Companion clock, when the heartbeat with the new mode arrived.
    pub at_ns: u64,
    /// The mode the vehicle was switched to.
    pub mode: u32,
}

/// An engagement under way.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Guiding {
    /// The heading held while the planner gives none.
    heading_rad: f64,
}

pub struct Engagement {
    config: EngagementConfig,
    target: Target,
    /// The mode in the latest heartbeat.
    mode: Option<u32>,
    last_guidance_ns: Option<u64>,
    /// When the current flow of guidance began.
    flow_started_ns: u64,
    guiding: Option<Guiding>,
    /// Set by a pilot's override, until the guidance pauses.
    overridden: bool,
    last_override: Option<PilotOverride>,
    last_mode_request_ns: Option<u64>,
    holds_gimbal: bool,
}

impl Engagement {
    pub fn new(config: EngagementConfig, target: Target) -> Self {
        Self {
            config,
            target,
            mode: None,
            last_guidance_ns: None,
            flow_started_ns: 0,
            guiding: None,
            overridden: false,
            last_override: None,
            last_mode_request_ns: None,
            holds_gimbal: false,
        }
    }

    /// Whether the planner's setpoints are reaching the vehicle now.
    pub fn engaged(&self, now_ns: u64) -> bool {
        self.guiding.is_some() && self.guidance_flowing(now_ns)
    }

    /// The last time the pilot took over, if ever.
    pub fn last_override(&self) -> Option<PilotOverride> {
        self.last_override
    }

    fn guidance_flowing(&self, now_ns: u64) -> bool {
        self.last_guidance_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.config.guidance_gap_ns)
    }

    /// The autopilot's heartbeat with `custom_mode`; `Some` when this is the pilot taking over.
    pub fn heartbeat(
        &mut self,
        custom_mode: u32,
        autopilot: Option<Autopilot>,
        now_ns: u64,
    ) -> Option<PilotOverride> {
        let previous = self.mode.replace(custom_mode);
        let guided = autopilot.map(Autopilot::guided_mode);
        let changed = previous.is_some_and(|p| p != custom_mode);
        // Into guided is what the bridge asks for; any other change is someone else's.
        if !(changed && self.engaged(now_ns) && Some(custom_mode) != guided) {
            return None;
        }
        let taken = PilotOverride {
            at_ns: now_ns,
            mode: custom_mode,
        };
        self.guiding = None;
        self.overridden = true;
        self.last_override = Some(taken);
        Some(taken)
    }

    /// A setpoint from the planner as the messages to send; `heading_rad` is the vehicle's
    /// heading now.
    pub fn guidance(
        &mut self,
        setpoint: &GuidanceSetpoint,
        heading_rad: Option<f64>,
        autopilot: Option<Autopilot>,
        now_ns: u64,
    ) -> Vec<Action> {
        let steering = match self.steer(setpoint, heading_rad, autopilot, now_ns) {
            Ok(steering) => steering,
            Err(why) => return vec![Action::Refused(why)],
        };
        let mut actions: Vec<Action> = steering
            .mode_request
            .map(Action::Command)
            .into_iter()
            .collect();
        actions.push(match guidance(&steering.setpoint, self.target) {
            Some(message) => Action::Send(message),
            None => Action::Refused("a guidance setpoint with NaN"),
        });
        actions
    }

    /// What a setpoint from the planner becomes: the setpoint with the held heading, and a
    /// request for the guided mode when the vehicle is in another; `Err` says why nothing is
    /// to be sent.
    pub fn steer(
        &mut self,
        setpoint: &GuidanceSetpoint,
        heading_rad: Option<f64>,
        autopilot: Option<Autopilot>,
        now_ns: u64,
    ) -> Result<Steering, &'static str> {
        let flowing = self.guidance_flowing(now_ns);
        self.last_guidance_ns = Some(now_ns);
        if self.overridden {
            if flowing {
                return Err("guidance after the pilot took over: not sent");
            }
            self.overridden = false;
        }
        let Some(autopilot) = autopilot else {
            return Err("guidance to an autopilot whose guided mode is unknown: not sent");
        };
        if !flowing {
            self.guiding = None;
            self.flow_started_ns = now_ns;
        }
        let guiding = match (self.guiding, heading_rad.filter(|h| h.is_finite())) {
            (Some(g), _) => g,
            (None, Some(heading_rad)) => *self.guiding.insert(Guiding { heading_rad }),
            (None, None) => return Err("guidance before the vehicle's heading is known: not sent"),
        };
        let guided = autopilot.guided_mode();
        let asked_lately = self
            .last_mode_request_ns
            .is_some_and(|t| now_ns.saturating_sub(t) < self.config.mode_request_interval_ns);
        // PX4 takes OFFBOARD only once setpoints are streaming.
        let warm = now_ns.saturating_sub(self.flow_started_ns) >= autopilot.guided_warmup_ns();
        let mode_request =
            (self.config.guided_on_guidance && self.mode != Some(guided) && warm && !asked_lately)
                .then(|| {
                    self.last_mode_request_ns = Some(now_ns);
                    CommandRequest {
                        command: MavCmd::MAV_CMD_DO_SET_MODE,
                        params: autopilot.set_mode_params(guided),
                        what: autopilot.guided_request(),
                    }
                });
        Ok(Steering {
            mode_request,
            setpoint: GuidanceSetpoint {
                yaw_rad: if setpoint.yaw_rad.is_finite() {
                    setpoint.yaw_rad
                } else {
                    guiding.heading_rad
                },
                ..*setpoint
            },
        })
    }

    /// A rate command from the gimbal service, for a mount of `mount` (`None`: conventions not
    /// known yet) at `pose`.
    pub fn gimbal(
        &mut self,
        command: &GimbalRateCommand,
        mount: Option<MountConventions>,
        pose: Option<&MountPose>,
    ) -> Vec<Action> {
        if command.mode == GimbalMode::Hold {
            if !self.holds_gimbal {
                return Vec::new();
            }
            self.holds_gimbal = false;
            let kind = mount.map_or(RateMessage::PitchYaw, |m| m.rate_message);
            return vec![
                // Zero rates in the mount's own frames: it holds where it is.
                Action::Send(rates_message(kind, 0.0, 0.0, self.target)),
                Action::Command(self.configure_gimbal(None, "give the gimbal back")),
            ];
        }
        let Some(mount) = mount else {
            return vec![Action::Refused(
                "a gimbal rate before the mount's conventions are known: not sent",
            )];
        };
        let Some(rates) = mount_rates(command, mount, pose, self.target) else {
            return vec![Action::Refused(
                "a gimbal rate with NaN, or for an earth-frame mount before the attitude is known: not sent",
            )];
        };
        let mut actions = Vec::new();
        if !self.holds_gimbal {
            self.holds_gimbal = true;
            actions.push(Action::Command(
                self.configure_gimbal(Some(mount.primary), "take the gimbal"),
            ));
        }
        actions.push(Action::Send(rates));
        actions
    }

    /// MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: `Some` takes primary control (-2, the sender, or
    /// our own ids), `None` gives it back (-3); secondary control left as it is (-1).
    fn configure_gimbal(&self, take: Option<PrimaryControl>, what: &'static str) -> CommandRequest {
        let (system, component) = match take {
            Some(PrimaryControl::Sender) => (-2.0, -2.0),
            Some(PrimaryControl::OwnIds) => {
                let (system, component) = self.config.own_ids;
                (f32::from(system), f32::from(component))
            }
            None => (-3.0, -3.0),
        };
        CommandRequest {
            command: MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            params: [
                system,
                component,
                -1.0,
                -1.0,
                0.0,
                0.0,
                f32::from(self.target.gimbal_device_id),
            ],
            what,
        }
    }
}

#[cfg(test)]
mod tests;
