//! pymavlink's telemetry log (`.tlog`, what MAVProxy and QGroundControl write): every frame as
//! it arrived, behind an 8-byte big-endian Unix time in microseconds. Read from bytes, so a
//! recording can be replayed through any receive step on its own arrival times.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader};

/// One frame of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct TlogRecord {
    /// When it arrived, Unix nanoseconds.
    pub arrival_ns: u64,
    pub header: MavHeader,
    pub message: MavMessage,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TlogError {
    #[error("no MAVLink frame at byte {at} (found {found:#04x})")]
    NoFrame { at: usize, found: u8 },
    #[error("the frame at byte {at} does not parse: {why}")]
    Unreadable { at: usize, why: String },
}

/// Every frame in `bytes`; a truncated last frame ends the log.
pub fn read(bytes: &[u8]) -> Result<Vec<TlogRecord>, TlogError> {
    let mut out = Vec::new();
    let mut at = 0;
    while at + 8 < bytes.len() {
        let mut stamp = [0u8; 8];
        stamp.copy_from_slice(&bytes[at..at + 8]);
        let frame = &bytes[at + 8..];
        if frame.len() < 3 {
            break;
        }
        let length = match frame[0] {
            // MAVLink 2: 10 header bytes, the payload, the CRC, a signature if flagged.
            0xFD => 12 + usize::from(frame[1]) + if frame[2] & 1 != 0 { 13 } else { 0 },
            0xFE => 8 + usize::from(frame[1]),
            found => return Err(TlogError::NoFrame { at, found }),
        };
        if length > frame.len() {
            break;
        }
        let mut reader = MavlinkReader::new(&frame[..length]);
        let (header, message) =
            reader
                .read_any_message::<MavMessage>()
                .map_err(|e| TlogError::Unreadable {
                    at,
                    why: format!("{e:?}"),
                })?;
        out.push(TlogRecord {
            arrival_ns: u64::from_be_bytes(stamp) * 1_000,
            header,
            message,
        });
        at += 8 + length;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::ardupilotmega::HEARTBEAT_DATA;

    use super::*;

    #[test]
    fn frames_come_back_with_their_arrival_and_a_bad_byte_is_named() {
        let mut bytes = 1_797_398_990_336_479u64.to_be_bytes().to_vec();
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 7,
        };
        let message = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        mavlink::write_v2_msg(&mut bytes, header, &message).unwrap();
        let records = read(&bytes).unwrap();
        assert_eq!(records.len(), 1);
        assert_eq!(records[0].arrival_ns, 1_797_398_990_336_479_000);
        assert_eq!(records[0].header, header);
        assert_eq!(records[0].message, message);
        bytes.extend(0u64.to_be_bytes());
        bytes.extend([0x42, 0, 0]);
        assert_eq!(
            read(&bytes),
            Err(TlogError::NoFrame {
                at: bytes.len() - 11,
                found: 0x42
            })
        );
    }
}
