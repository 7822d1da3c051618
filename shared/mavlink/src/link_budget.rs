//! What the link carries each way against what a serial port can carry: MAVLink has no flow
//! control, so a UART past its rate drops whole frames, in bursts, silently.

use trackdrop_config::Invalid;

use crate::streams::MessageKind;

/// MAVLink 2's frame around the payload: 10 header bytes and the 2-byte checksum (unsigned).
pub const MAVLINK2_OVERHEAD_BYTES: usize = 12;
/// A UART at 8N1 sends a start and a stop bit with each byte.
pub const BITS_PER_SERIAL_BYTE: f64 = 10.0;

/// One message sent at a rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flow {
    pub kind: MessageKind,
    pub rate_hz: f64,
}

impl Flow {
    pub fn new(kind: MessageKind, rate_hz: f64) -> Self {
        Self { kind, rate_hz }
    }

    /// At its full length: a frame with trailing zeros is shorter, but one cannot count on it.
    pub fn bytes_per_s(&self) -> f64 {
        (MAVLINK2_OVERHEAD_BYTES + self.kind.payload_bytes) as f64 * self.rate_hz
    }
}

/// The load of one direction of the link.
#[derive(Debug, Clone, PartialEq)]
pub struct Direction {
    pub flows: Vec<Flow>,
}

impl Direction {
    pub fn bit_s(&self) -> f64 {
        self.flows.iter().map(Flow::bytes_per_s).sum::<f64>() * BITS_PER_SERIAL_BYTE
    }
}

/// Both directions, against a serial port's baud rate.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkBudget {
    pub to_companion: Direction,
    pub to_autopilot: Direction,
}

impl LinkBudget {
    /// The busier direction's share of `baud` (a UART is full duplex: each way has it all).
    pub fn load(&self, baud: u32) -> f64 {
        self.to_companion.bit_s().max(self.to_autopilot.bit_s()) / f64::from(baud)
    }

    /// Refuses a load above `max_load` of `baud`, saying what takes the most.
    pub fn check(&self, baud: u32, max_load: f64) -> Result<(), Invalid> {
        let load = self.load(baud);
        if load <= max_load {
            return Ok(());
        }
        let (name, direction) = match self.to_companion.bit_s() >= self.to_autopilot.bit_s() {
            true => ("autopilot to companion", &self.to_companion),
            false => ("companion to autopilot", &self.to_autopilot),
        };
        let mut flows = direction.flows.clone();
        flows.sort_by(|a, b| b.bytes_per_s().total_cmp(&a.bytes_per_s()));
        let largest: Vec<String> = flows
            .iter()
            .take(4)
            .map(|f| {
                format!(
                    "{} at {} Hz {:.1} kbit/s",
                    f.kind.name,
                    f.rate_hz,
                    f.bytes_per_s() * BITS_PER_SERIAL_BYTE * 1e-3
                )
            })
            .collect();
        Err(Invalid::new(
            "streams",
            format!(
                "the link would carry {:.1} kbit/s {name}, {:.0}% of {baud} baud (at most \
                 {:.0}%): lower the stream rates or raise the baud rate; largest: {}",
                direction.bit_s() * 1e-3,
                load * 100.0,
                max_load * 100.0,
                largest.join(", ")
            ),
        ))
    }
}

/// What an ArduPilot sends on a port beside the streams asked of it: every `SRn_`/`MAVn_`
/// stream group defaults to 0 Hz on ArduCopter (`ArduCopter/GCS_MAVLink_Copter.cpp`,
/// `GCS_MAVLINK_Parameters::var_info`), so a companion's port carries the heartbeat, a TIMESYNC
/// request every 10 s (`GCS_MAVLINK::update_send`, `send_timesync`), and the answers to what it
/// sends: a COMMAND_ACK per command and the odd STATUSTEXT (a second's worth held in reserve).
pub fn ardupilot_own_flows(commands_hz: f64) -> Vec<Flow> {
    use mavlink::dialects::ardupilotmega::{
        COMMAND_ACK_DATA, HEARTBEAT_DATA, STATUSTEXT_DATA, TIMESYNC_DATA,
    };
    vec![
        Flow::new(MessageKind::of::<HEARTBEAT_DATA>(), 1.0),
        Flow::new(MessageKind::of::<TIMESYNC_DATA>(), 0.1),
        Flow::new(MessageKind::of::<COMMAND_ACK_DATA>(), commands_hz),
        Flow::new(MessageKind::of::<STATUSTEXT_DATA>(), 1.0),
    ]
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::ardupilotmega::{ATTITUDE_DATA, HEARTBEAT_DATA};

    use super::*;

    #[test]
    fn a_flow_costs_its_full_frame_and_a_serial_byte_ten_bits() {
        // ATTITUDE: 28 payload bytes, 40 on the wire; 50 Hz is 2000 B/s, 20 kbit/s at 8N1.
        let attitude = Flow::new(MessageKind::of::<ATTITUDE_DATA>(), 50.0);
        assert_eq!(attitude.kind.payload_bytes, 28);
        assert_eq!(attitude.bytes_per_s(), 2000.0);
        let budget = LinkBudget {
            to_companion: Direction {
                flows: vec![attitude],
            },
            to_autopilot: Direction {
                flows: vec![Flow::new(MessageKind::of::<HEARTBEAT_DATA>(), 1.0)],
            },
        };
        assert_eq!(budget.to_companion.bit_s(), 20_000.0);
        assert!((budget.load(57_600) - 20_000.0 / 57_600.0).abs() < 1e-12);
        assert!(budget.check(57_600, 0.8).is_ok());
        let error = budget.check(19_200, 0.8).unwrap_err().to_string();
        assert!(error.contains("104% of 19200 baud"), "{error}");
        assert!(error.contains("ATTITUDE at 50 Hz 20.0 kbit/s"), "{error}");
    }
}
