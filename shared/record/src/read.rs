use std::path::Path;

use crate::RecordError;

/// A log read into memory (SIL and flight logs are tens of megabytes).
pub struct LogReader {
    bytes: Vec<u8>,
}

/// What a pass over a log found.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ReadSummary {
    pub messages: u64,
    /// Why reading stopped early: the tail of a log whose recorder did not finish it.
    pub truncated: Option<String>,
}

impl LogReader {
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let bytes = std::fs::read(path).map_err(|source| RecordError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self { bytes })
    }

    pub fn from_bytes(bytes: Vec<u8>) -> Self {
        Self { bytes }
    }

    /// Hands every message to `visit` as (topic, log time, publish time, JSON) in file order.
    /// A damaged or unfinished tail ends the pass and is reported, not an error: everything
    /// before it is still the flight.
    pub fn for_each(
        &self,
        mut visit: impl FnMut(&str, u64, u64, &[u8]),
    ) -> Result<ReadSummary, RecordError> {
        let options = mcap::read::Options::IgnoreEndMagic.into();
        let stream = mcap::MessageStream::new_with_options(&self.bytes, options)?;
        let mut summary = ReadSummary::default();
        for message in stream {
            match message {
                Ok(m) => {
                    visit(&m.channel.topic, m.log_time, m.publish_time, &m.data);
                    summary.messages += 1;
                }
                Err(e) => {
                    summary.truncated = Some(e.to_string());
                    break;
                }
            }
        }
        Ok(summary)
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use trackdrop_messages::{topics, FrameHeader, Header, PixelEncoding, UavState};

    use crate::{LogWriter, FRAME_TOPIC, IMAGE_TOPIC};

    use super::*;

    fn state(i: u64) -> UavState {
        UavState {
            header: Header {
                stamp_ns: 1_000 + i,
                seq: i,
                ..Default::default()
            },
            position_ned_m: [i as f64 * 0.1, 0.2, -20.0],
            velocity_ned_m_s: [f64::NAN, 0.0, 0.0],
            ..Default::default()
        }
    }

    fn write_log(messages: u64, finish: bool) -> Vec<u8> {
        let mut log = LogWriter::new(Cursor::new(Vec::new()), 4096).unwrap();
        for i in 0..messages {
            log.message(topics::UAV_STATE.name(), 5_000 + i, &state(i))
                .unwrap();
        }
        let frame = FrameHeader::packed(Header::default(), 640, 480, PixelEncoding::Bgr8);
        log.frame(9_000, &frame).unwrap();
        log.jpeg(9_001, 8_000, &[0xff, 0xd8, 0xff]).unwrap();
        if finish {
            log.finish().unwrap().into_inner()
        } else {
            // A crash after the last flush: the bytes so far are the file.
            log.flush().unwrap();
            log.into_unfinished().into_inner()
        }
    }

    /// Topic, log time, publish time, JSON.
    type Record = (String, u64, u64, Vec<u8>);

    fn read_all(bytes: Vec<u8>) -> (ReadSummary, Vec<Record>) {
        let mut seen = Vec::new();
        let summary = LogReader::from_bytes(bytes)
            .for_each(|topic, log, publish, data| {
                seen.push((topic.to_owned(), log, publish, data.to_vec()))
            })
            .unwrap();
        (summary, seen)
    }

    #[test]
    fn messages_come_back_in_order_as_json_with_their_times() {
        let (summary, seen) = read_all(write_log(500, true));
        assert_eq!((summary.messages, summary.truncated), (502, None));
        assert_eq!(seen.len(), 502);
        let (topic, log, publish, data) = &seen[7];
        assert_eq!(
            (topic.as_str(), *log, *publish),
            ("autopilot/uav_state", 5_007, 1_007)
        );
        let value: serde_json::Value = serde_json::from_slice(data).unwrap();
        assert_eq!(value["position_ned_m"][0], 0.7000000000000001);
        assert!(
            value["velocity_ned_m_s"][0].is_null(),
            "NaN is null in JSON"
        );
        assert_eq!(seen[500].0, FRAME_TOPIC);
        let image: serde_json::Value = serde_json::from_slice(&seen[501].3).unwrap();
        assert_eq!(
            (seen[501].0.as_str(), image["data"].as_str()),
            (IMAGE_TOPIC, Some("/9j/"))
        );
        assert_eq!(image["timestamp"]["nsec"], 8_000);
    }

    #[test]
    fn a_log_cut_short_by_a_crash_reads_up_to_its_last_flushed_chunk() {
        let whole = write_log(2_000, false);
        let (summary, seen) = read_all(whole.clone());
        assert_eq!(seen.len(), 2_002, "everything flushed is there");
        assert!(summary.truncated.is_none(), "{summary:?}");
        // Cut in the middle of a chunk, as a power loss would.
        let (summary, seen) = read_all(whole[..whole.len() * 2 / 3].to_vec());
        assert!(summary.truncated.is_some());
        assert!(seen.len() > 500 && seen.len() < 2_000, "{}", seen.len());
        for (i, (_, log, _, _)) in seen.iter().enumerate() {
            assert_eq!(*log, 5_000 + i as u64, "in order, nothing garbled");
        }
    }
}
