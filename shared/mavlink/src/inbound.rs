//! What the autopilot says, one message at a time: state for the bus on the companion's clock,
//! and the heartbeats and acknowledgements the bridge waits for. Pure, so that the receive path
//! is tested and fuzzed without a link.

use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavSeverity,
};
use mavlink::MavHeader;
use trackdrop_messages::{GimbalState, UavState};

use crate::boot_clock::{BootClock, RoundTripRefused, Source};
use crate::gimbal::GimbalReader;
use crate::profile::{Autopilot, Overrides, UnknownAutopilot};
use crate::state::StateAssembler;
use crate::vehicle::VehicleReader;
use crate::{Rejected, Target};

/// What one message means for the bridge.
#[derive(Debug, Clone, PartialEq)]
pub enum Inbound {
    /// For `uav/state`, stamped on the companion's clock.
    Uav(UavState),
    /// For `gimbal/state`, stamped on the companion's clock.
    Gimbal(GimbalState),
    /// The autopilot's own heartbeat: its flight mode, whether it is armed, and whose
    /// conventions it speaks (`Err` for an autopilot the bridge knows none of).
    Heartbeat {
        custom_mode: u32,
        armed: bool,
        autopilot: Result<Autopilot, UnknownAutopilot>,
    },
    Ack {
        command: MavCmd,
        result: MavResult,
    },
    Text {
        severity: MavSeverity,
        text: String,
    },
    /// The autopilot asks for our time (TIMESYNC with `tc1` 0): answer with `ts1` echoed.
    TimeRequest {
        ts1: i64,
    },
    /// The autopilot answered our TIMESYNC sent at `sent_ns` (its `ts1`), its clock reading
    /// `autopilot_ns`; the bridge checks it was ours and hands it to
    /// [`Receiver::round_trip`].
    TimeAnswer {
        sent_ns: u64,
        autopilot_ns: u64,
    },
    /// Bad values, counted as a rejected input.
    Rejected(Rejected),
    /// Good, but state needs another stream first (an attitude before any position).
    Waiting,
    /// From our autopilot, but nothing the stack uses.
    Unused,
    /// From another system on the link: not ours to count.
    Foreign,
}

pub struct Receiver {
    target: Target,
    overrides: Overrides,
    /// The configured autopilot, or the one the last heartbeat named.
    autopilot: Option<Autopilot>,
    /// An autopilot heartbeat has come: until then a gimbal status waits for its conventions.
    heard: bool,
    boot: BootClock,
    assembler: StateAssembler,
    gimbal: GimbalReader,
    vehicle: VehicleReader,
}

/// How old a position may be when it is carried to an attitude.
const MAX_POSITION_AGE_NS: u64 = 200_000_000;

impl Receiver {
    pub fn new(target: Target, overrides: Overrides) -> Self {
        Self {
            target,
            overrides,
            autopilot: overrides.autopilot,
            heard: false,
            boot: BootClock::default(),
            assembler: StateAssembler::new(MAX_POSITION_AGE_NS),
            gimbal: GimbalReader::default(),
            vehicle: VehicleReader::default(),
        }
    }

    /// A TIMESYNC round trip of ours: from now on it sets the boot clock's offset.
    pub fn round_trip(
        &mut self,
        sent_ns: u64,
        autopilot_ns: u64,
        received_ns: u64,
    ) -> Result<(), RoundTripRefused> {
        self.boot.round_trip(sent_ns, autopilot_ns, received_ns)
    }

    /// How the boot clock's offset is learned now.
    pub fn time_source(&self) -> Source {
        self.boot.source()
    }

    /// The latest of what the autopilot said of the vehicle (battery, GNSS, landed, home).
    pub fn vehicle(&self) -> &VehicleReader {
        &self.vehicle
    }

    /// The autopilot whose conventions apply: configured, or detected from its heartbeat.
    pub fn autopilot(&self) -> Option<Autopilot> {
        self.autopilot
    }

    /// `message` as it arrived at `arrival_ns` (companion clock).
    pub fn receive(
        &mut self,
        header: &MavHeader,
        message: &MavMessage,
        arrival_ns: u64,
    ) -> Inbound {
        if header.system_id != u32::from(self.target.system) {
            return Inbound::Foreign;
        }
        let state = |result: Result<Inbound, Rejected>| match result {
            Ok(inbound) => inbound,
            Err(e) if e.is_waiting() => Inbound::Waiting,
            Err(e) => Inbound::Rejected(e),
        };
        match message {
            // Components that are no autopilot (a gimbal, a camera, a GCS) say INVALID.
            MavMessage::HEARTBEAT(h)
                if header.component_id == self.target.component
                    && h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID =>
            {
                let detected = Autopilot::detect(h.autopilot, h.mavtype);
                let autopilot = match self.overrides.autopilot {
                    Some(configured) => Ok(configured),
                    None => detected,
                };
                self.autopilot = autopilot.ok();
                self.heard = true;
                Inbound::Heartbeat {
                    custom_mode: h.custom_mode,
                    armed: h
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    autopilot,
                }
            }
            MavMessage::ATTITUDE(a) => {
                let stamp = self.boot.stamp(a.time_boot_ms, arrival_ns);
                state(self.assembler.attitude(stamp, a).map(Inbound::Uav))
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let stamp = self.boot.stamp(p.time_boot_ms, arrival_ns);
                state(
                    self.assembler
                        .local_position(stamp, p)
                        .map(|()| Inbound::Unused),
                )
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                self.boot.stamp(g.time_boot_ms, arrival_ns);
                self.assembler.global_position(g);
                Inbound::Unused
            }
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => {
                let stamp = self.boot.stamp(g.time_boot_ms, arrival_ns);
                let Some(mount) = self.overrides.mount(self.autopilot) else {
                    // Before the first heartbeat this is good input, early; after one from an
                    // autopilot whose conventions are not known, it cannot be read.
                    return match self.heard {
                        false => Inbound::Waiting,
                        true => Inbound::Rejected(Rejected::UnknownConventions),
                    };
                };
                let attitude = self.assembler.ned_from_body();
                state(
                    self.gimbal
                        .read(stamp, g, mount, attitude)
                        .map(Inbound::Gimbal),
                )
            }
            MavMessage::COMMAND_ACK(ack) => Inbound::Ack {
                command: ack.command,
                result: ack.result,
            },
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => Inbound::TimeRequest { ts1: t.ts1 },
            MavMessage::TIMESYNC(t) if t.tc1 > 0 && t.ts1 > 0 => Inbound::TimeAnswer {
                sent_ns: t.ts1 as u64,
                autopilot_ns: t.tc1 as u64,
            },
            MavMessage::STATUSTEXT(s) => Inbound::Text {
                severity: s.severity,
                text: s
                    .text
                    .to_str()
                    .unwrap_or("(not UTF-8)")
                    .trim_end_matches('\0')
                    .to_owned(),
            },
            // Only the autopilot speaks for the vehicle (a gimbal or a camera may send its
            // own SYS_STATUS).
            _ if header.component_id == self.target.component => {
                self.vehicle.read(message);
                Inbound::Unused
            }
            _ => Inbound::Unused,
        }
    }
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::ardupilotmega::{
        MavType, ATTITUDE_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, STATUSTEXT_DATA,
    };

    use super::*;

    const TARGET: Target = Target {
        system: 1,
        component: 1,
        gimbal_device_id: 0,
    };

    fn from(system: u32, component: u8) -> MavHeader {
        MavHeader {
            system_id: system,
            component_id: component,
            sequence: 0,
        }
    }

    fn attitude(time_boot_ms: u32, roll: f32) -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms,
            roll,
            ..Default::default()
        })
    }

    #[test]
    fn state_needs_a_position_first_and_is_stamped_on_the_companion_clock() {
        let mut receiver = Receiver::new(TARGET, Overrides::default());
        let ours = from(1, 1);
        assert_eq!(
            receiver.receive(&ours, &attitude(1_000, 0.0), 5_000_000_000),
            Inbound::Waiting
        );
        let position = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1_010,
            x: 3.0,
            vx: 2.0,
            ..Default::default()
        });
        let arrival = 5_012_000_000;
        assert_eq!(receiver.receive(&ours, &position, arrival), Inbound::Unused);
        // Boot 1000 ms arrived at 5 s: offset 4 s; the attitude 20 ms after the position.
        let Inbound::Uav(state) = receiver.receive(&ours, &attitude(1_030, 0.0), 5_033_000_000)
        else {
            panic!("no state");
        };
        assert_eq!(state.header.stamp_ns, 5_030_000_000);
        assert!((state.position_ned_m[0] - 3.04).abs() < 1e-9, "{state:?}");
    }

    #[test]
    fn other_systems_bad_values_and_what_the_bridge_does_not_use_are_told_apart() {
        let mut receiver = Receiver::new(TARGET, Overrides::default());
        let beat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            ..Default::default()
        });
        assert_eq!(receiver.receive(&from(2, 1), &beat, 1), Inbound::Foreign);
        assert_eq!(receiver.autopilot(), None);
        assert_eq!(
            receiver.receive(&from(1, 1), &beat, 1),
            Inbound::Heartbeat {
                custom_mode: 4,
                armed: true,
                autopilot: Ok(Autopilot::ArduCopter)
            }
        );
        assert_eq!(receiver.autopilot(), Some(Autopilot::ArduCopter));
        // The gimbal's own heartbeat is not the autopilot's.
        assert_eq!(receiver.receive(&from(1, 154), &beat, 1), Inbound::Unused);
        assert_eq!(
            receiver.receive(&from(1, 1), &attitude(10, f32::NAN), 2),
            Inbound::Rejected(Rejected::NotFinite("ATTITUDE"))
        );
        let text = STATUSTEXT_DATA {
            text: "Gripper released".into(),
            ..Default::default()
        };
        let Inbound::Text { text, .. } =
            receiver.receive(&from(1, 1), &MavMessage::STATUSTEXT(text), 3)
        else {
            panic!("no text");
        };
        assert_eq!(text, "Gripper released");
    }

    #[test]
    fn a_gimbal_status_waits_for_the_first_heartbeat_and_is_refused_after_an_unknown_one() {
        let mut receiver = Receiver::new(TARGET, Overrides::default());
        let status = MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(
            mavlink::dialects::ardupilotmega::GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
                q: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            },
        );
        assert_eq!(receiver.receive(&from(1, 1), &status, 1), Inbound::Waiting);
        let paparazzi = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            autopilot: MavAutopilot::MAV_AUTOPILOT_PPZ,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            ..Default::default()
        });
        let Inbound::Heartbeat { autopilot, .. } = receiver.receive(&from(1, 1), &paparazzi, 2)
        else {
            panic!("no heartbeat")
        };
        assert!(autopilot.is_err());
        assert_eq!(
            receiver.receive(&from(1, 1), &status, 3),
            Inbound::Rejected(Rejected::UnknownConventions)
        );
    }
}
