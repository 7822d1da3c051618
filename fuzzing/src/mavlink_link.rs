//! The bridge's receive path: bytes off the link (`mavlink_frames`), or well-framed messages
//! with arbitrary contents (`mavlink_messages`, which gets past the CRC a fuzzer cannot guess).

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};
use trackdrop_mavlink::inbound::{Inbound, Receiver};
use trackdrop_mavlink::profile::{Autopilot, GimbalAttitude, Overrides};
use trackdrop_mavlink::Target;

const TARGET: Target = Target {
    system: 1,
    component: 1,
    gimbal_device_id: 0,
};

/// Messages 10 ms apart, from a companion clock that started a while ago.
struct Link {
    receiver: Receiver,
    arrival_ns: u64,
}

impl Link {
    fn new(selector: u8) -> Self {
        let frame = if selector & 1 == 0 {
            GimbalAttitude::Joints
        } else {
            GimbalAttitude::Earth
        };
        // Half the inputs learn the autopilot from their own heartbeats.
        let overrides = Overrides {
            autopilot: (selector & 2 == 0).then_some(Autopilot::ArduCopter),
            gimbal_attitude: Some(frame),
            gimbal_pitch_rate: None,
        };
        Self {
            receiver: Receiver::new(TARGET, overrides),
            arrival_ns: 1_000_000_000_000,
        }
    }

    fn receive(&mut self, header: &MavHeader, message: &MavMessage) {
        self.arrival_ns += 10_000_000;
        let inbound = self.receiver.receive(header, message, self.arrival_ns);
        let (stamp_ns, values) = match &inbound {
            Inbound::Uav(s) => (
                s.header.stamp_ns,
                [
                    &s.position_ned_m[..],
                    &s.velocity_ned_m_s,
                    &s.ned_from_body_wxyz,
                    &s.body_rates_rad_s,
                ]
                .concat(),
            ),
            Inbound::Gimbal(g) => (
                g.header.stamp_ns,
                vec![
                    g.yaw_rad,
                    g.tilt_rad,
                    g.roll_rad,
                    g.yaw_rate_rad_s,
                    g.tilt_rate_rad_s,
                ],
            ),
            _ => return,
        };
        assert!(
            values.iter().all(|v| v.is_finite()),
            "non-finite state on the bus: {inbound:?}"
        );
        assert!(
            stamp_ns <= self.arrival_ns,
            "state stamped {stamp_ns} after its arrival {}",
            self.arrival_ns
        );
    }
}

pub fn mavlink_frames(data: &[u8]) {
    let Some((&selector, bytes)) = data.split_first() else {
        return;
    };
    let mut link = Link::new(selector);
    let mut reader = mavlink::MavlinkReader::new(bytes);
    loop {
        match reader.read_any_message::<MavMessage>() {
            Ok((header, message)) => link.receive(&header, &message),
            // The bytes are used up.
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(mavlink::error::MessageReadError::Parse(_)) => {}
        }
    }
}

/// `data`: a selector byte, then records of [system id, component id, message id (3 bytes,
/// little-endian), payload length, payload].
pub fn mavlink_messages(data: &[u8]) {
    let Some((&selector, mut rest)) = data.split_first() else {
        return;
    };
    let mut link = Link::new(selector);
    while let [system, component, id0, id1, id2, length, tail @ ..] = rest {
        let length = usize::from(*length).min(tail.len());
        let (payload, next) = tail.split_at(length);
        rest = next;
        let id = u32::from_le_bytes([*id0, *id1, *id2, 0]);
        let Ok(message) = MavMessage::parse(MavlinkVersion::V2, id, payload) else {
            continue;
        };
        let header = MavHeader {
            system_id: u32::from(*system),
            component_id: *component,
            sequence: 0,
        };
        link.receive(&header, &message);
    }
}
