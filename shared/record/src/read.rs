//! Reading a flight log: the MCAP specification's records, walked with every length checked
//! against the bytes that are there. mcap 0.26's own readers take a damaged length on trust
//! (an addition that overflows, a subtraction that underflows, a string's claimed length
//! reserved before it is read); the `flight_log` fuzz target found all three, and a reader of
//! logs from crashed recorders and broken SD cards cannot have them.

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

use crate::RecordError;

const MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// Far above any chunk the recorder writes (it closes them at a few MiB).
const MAX_CHUNK_BYTES: usize = 256 << 20;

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

/// Little-endian fields of a record body, each read only if the body holds it.
struct Fields<'a> {
    body: &'a [u8],
    what: &'static str,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if n > self.body.len() {
            return Err(format!(
                "{} wants {n} more bytes, {} are left",
                self.what,
                self.body.len()
            ));
        }
        let (taken, rest) = self.body.split_at(n);
        self.body = rest;
        Ok(taken)
    }

    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(
            self.take(2)?.try_into().expect("2 bytes"),
        ))
    }

    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }

    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }

    /// A field after its u32 length (strings); a length beyond the body is an error, never an
    /// allocation.
    fn short_prefixed(&mut self) -> Result<&'a [u8], String> {
        let len = self.u32()?;
        self.take(usize::try_from(len).unwrap_or(usize::MAX))
    }

    /// A field after its u64 length (records, a chunk's records).
    fn long_prefixed(&mut self) -> Result<&'a [u8], String> {
        let len = self.u64()?;
        self.take(usize::try_from(len).unwrap_or(usize::MAX))
    }
}

/// The records of `bytes` in order: (opcode, body).
fn records(mut bytes: &[u8]) -> impl Iterator<Item = Result<(u8, &[u8]), String>> {
    std::iter::from_fn(move || {
        if bytes.is_empty() {
            return None;
        }
        let mut fields = Fields {
            body: bytes,
            what: "a record",
        };
        let record = fields
            .take(1)
            .and_then(|opcode| Ok((opcode[0], fields.long_prefixed()?)));
        bytes = if record.is_ok() { fields.body } else { &[] };
        Some(record)
    })
}

const CHANNEL: u8 = 0x04;
const MESSAGE: u8 = 0x05;
const CHUNK: u8 = 0x06;
const DATA_END: u8 = 0x0f;
const FOOTER: u8 = 0x02;

/// One pass: channels are learnt, messages handed over, chunks opened.
struct Pass<'v, V> {
    topics: HashMap<u16, String>,
    visit: &'v mut V,
    messages: u64,
}

impl<V: FnMut(&str, u64, u64, &[u8])> Pass<'_, V> {
    /// Reads `bytes` as records, up to the end of the data section.
    fn walk(&mut self, bytes: &[u8], in_chunk: bool) -> Result<(), String> {
        for record in records(bytes) {
            let (opcode, body) = record?;
            match opcode {
                CHANNEL => {
                    let mut f = Fields {
                        body,
                        what: "a channel",
                    };
                    let id = f.u16()?;
                    f.u16()?;
                    let topic = std::str::from_utf8(f.short_prefixed()?)
                        .map_err(|_| format!("channel {id}: its topic is not UTF-8"))?;
                    self.topics.insert(id, topic.to_owned());
                }
                MESSAGE => {
                    let mut f = Fields {
                        body,
                        what: "a message",
                    };
                    let channel = f.u16()?;
                    f.u32()?;
                    let (log_time, publish_time) = (f.u64()?, f.u64()?);
                    let topic = self
                        .topics
                        .get(&channel)
                        .ok_or_else(|| format!("a message on unknown channel {channel}"))?;
                    (self.visit)(topic, log_time, publish_time, f.body);
                    self.messages += 1;
                }
                CHUNK if !in_chunk => {
                    let mut f = Fields {
                        body,
                        what: "a chunk",
                    };
                    f.take(16)?; // the message time range
                    let size = usize::try_from(f.u64()?).unwrap_or(usize::MAX);
                    f.u32()?; // the CRC of the uncompressed records
                    let compression = f.short_prefixed()?;
                    let compressed = f.long_prefixed()?;
                    let records = match compression {
                        b"" => Cow::Borrowed(compressed),
                        b"zstd" => Cow::Owned(
                            zstd::bulk::decompress(compressed, size.min(MAX_CHUNK_BYTES))
                                .map_err(|e| format!("a chunk does not decompress: {e}"))?,
                        ),
                        other => {
                            return Err(format!(
                                "chunks compressed with {:?} are not supported",
                                String::from_utf8_lossy(other)
                            ))
                        }
                    };
                    self.walk(&records, true)?;
                }
                // The summary after the data section repeats what it said.
                DATA_END | FOOTER if !in_chunk => return Ok(()),
                _ => {}
            }
        }
        Ok(())
    }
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
        let Some(data) = self.bytes.strip_prefix(MAGIC) else {
            return Err(RecordError::NotMcap);
        };
        let mut pass = Pass {
            topics: HashMap::new(),
            visit: &mut visit,
            messages: 0,
        };
        // A log that ends between records without its data end is a crashed recorder's last
        // flush: whole, if unfinished.
        let truncated = pass.walk(data, false).err();
        Ok(ReadSummary {
            messages: pass.messages,
            truncated,
        })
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
    fn a_foreign_channel_takes_its_schema_once_and_refuses_a_first_message_without_it() {
        let mut log = LogWriter::new(Cursor::new(Vec::new()), 4096).unwrap();
        let schema = crate::ChannelSchema {
            name: "foxglove.Log",
            encoding: "protobuf",
            data: b"descriptor",
            message_encoding: "protobuf",
        };
        let refused = log.foreign("foxglove/log", None, 1, 1, b"a");
        assert!(
            matches!(refused, Err(RecordError::NoSchema { .. })),
            "{refused:?}"
        );
        assert!(!log.has_channel("foxglove/log"));
        log.foreign("foxglove/log", Some(&schema), 2, 2, b"b")
            .unwrap();
        assert!(log.has_channel("foxglove/log"));
        log.foreign("foxglove/log", None, 3, 3, b"c").unwrap();
        let (summary, seen) = read_all(log.finish().unwrap().into_inner());
        assert_eq!(summary.messages, 2);
        let data: Vec<&[u8]> = seen.iter().map(|r| r.3.as_slice()).collect();
        assert_eq!(data, [b"b", b"c"]);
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

    #[test]
    fn a_damaged_record_length_is_a_truncation_not_a_crash() {
        let mut bytes = write_log(10, true);
        // The first record after the 8-byte magic: opcode, then its u64 length.
        bytes[9..17].copy_from_slice(&(u64::MAX - 3).to_le_bytes());
        let (summary, seen) = read_all(bytes);
        assert!(seen.is_empty());
        assert!(summary.truncated.is_some(), "{summary:?}");
    }

    #[test]
    fn a_damaged_string_length_is_an_error_not_a_huge_allocation() {
        let mut mcap = mcap::WriteOptions::new()
            .compression(None)
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let channel = mcap
            .add_channel(0, "autopilot/uav_state", "json", &Default::default())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 1,
            publish_time: 2,
        };
        mcap.write_to_known_channel(&header, b"{}").unwrap();
        mcap.finish().unwrap();
        let mut bytes = mcap.into_inner().into_inner();
        let (_, seen) = read_all(bytes.clone());
        assert_eq!(seen.len(), 1);
        let topic = bytes
            .windows(19)
            .position(|w| w == b"autopilot/uav_state")
            .unwrap();
        // The topic's length prefix claims 4 GB.
        bytes[topic - 4..topic].copy_from_slice(&u32::MAX.to_le_bytes());
        let (summary, seen) = read_all(bytes);
        assert!(seen.is_empty());
        let why = summary.truncated.unwrap();
        assert!(
            why.contains("a channel wants 4294967295 more bytes"),
            "{why}"
        );
    }
}
