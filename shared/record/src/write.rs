use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use base64::Engine;
use serde::Serialize;
use trackdrop_messages::{FrameHeader, Message, SCHEMA_VERSION};

use crate::{RecordError, FRAME_TOPIC, IMAGE_TOPIC};

/// Foxglove's schema for a compressed image, as JSON schema (its `data` is base64 in JSON).
const COMPRESSED_IMAGE_SCHEMA: &str = r#"{"title":"foxglove.CompressedImage","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]},"frame_id":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"}},"required":["timestamp","frame_id","data","format"]}"#;

/// What a channel's messages are: its schema (name, encoding, data) and the messages' own
/// encoding.
#[derive(Debug, Clone, Copy)]
pub struct ChannelSchema<'a> {
    pub name: &'a str,
    pub encoding: &'a str,
    pub data: &'a [u8],
    pub message_encoding: &'a str,
}

/// The metadata record holding the wire schema (`trackdrop schema`), under the key `json`.
pub const SCHEMA_METADATA: &str = "trackdrop.schema";

pub struct LogWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    /// Each message type's JSON Schema, by its name in the wire schema.
    json_schemas: &'static BTreeMap<String, String>,
    /// Channel id and next sequence number per topic.
    channels: HashMap<String, (u16, u32)>,
    written_bytes: u64,
}

impl LogWriter<BufWriter<File>> {
    pub fn create(path: &Path, chunk_bytes: u64) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Open {
            path: path.to_owned(),
            source,
        })?;
        Self::new(BufWriter::new(file), chunk_bytes)
    }
}

#[derive(Serialize)]
struct FoxgloveTime {
    sec: u64,
    nsec: u64,
}

#[derive(Serialize)]
struct CompressedImage<'a> {
    timestamp: FoxgloveTime,
    frame_id: &'a str,
    data: String,
    format: &'a str,
}

impl<W: Write + Seek> LogWriter<W> {
    pub fn new(out: W, chunk_bytes: u64) -> Result<Self, RecordError> {
        let mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(chunk_bytes))
            .profile("")
            .library(concat!("trackdrop-record ", env!("CARGO_PKG_VERSION")))
            .create(out)?;
        let schema = trackdrop_schema::rendered()?;
        let mut log = Self {
            json_schemas: &schema.json_schemas,
            mcap,
            channels: HashMap::new(),
            written_bytes: 0,
        };
        log.metadata(
            SCHEMA_METADATA,
            BTreeMap::from([("json".to_owned(), schema.json.clone())]),
        )?;
        Ok(log)
    }

    /// A metadata record (what flew: the deploy, the configs, the build).
    pub fn metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        Ok(self.mcap.write_metadata(&mcap::records::Metadata {
            name: name.to_owned(),
            metadata,
        })?)
    }

    /// The JSON Schema of a message type, by its Rust name (`trackdrop::Tracks`).
    fn json_schema(&self, type_name: &str) -> &str {
        self.json_schemas
            .get(trackdrop_messages::wire::schema_name(type_name))
            .map_or(r#"{"type":"object"}"#, String::as_str)
    }

    /// Roughly the bytes handed to the file so far (before compression), for rotation.
    pub fn written_bytes(&self) -> u64 {
        self.written_bytes
    }

    /// The channel of `topic`, added on its first message with `schema`, or without one with
    /// the generated schema of the type called `schema_name`.
    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: Option<&str>,
    ) -> Result<u16, RecordError> {
        if let Some((id, _)) = self.channels.get(topic) {
            return Ok(*id);
        }
        let schema = schema
            .unwrap_or_else(|| self.json_schema(schema_name))
            .to_owned();
        let json = ChannelSchema {
            name: schema_name,
            encoding: "jsonschema",
            data: schema.as_bytes(),
            message_encoding: "json",
        };
        self.add_channel(topic, &json)
    }

    fn add_channel(&mut self, topic: &str, schema: &ChannelSchema) -> Result<u16, RecordError> {
        let schema_id = self
            .mcap
            .add_schema(schema.name, schema.encoding, schema.data)?;
        let metadata = BTreeMap::from([(
            "trackdrop_schema_version".to_owned(),
            SCHEMA_VERSION.to_string(),
        )]);
        let id = self
            .mcap
            .add_channel(schema_id, topic, schema.message_encoding, &metadata)?;
        self.channels.insert(topic.to_owned(), (id, 0));
        Ok(id)
    }

    /// Whether `topic` has its channel: a foreign message's schema is needed only before.
    pub fn has_channel(&self, topic: &str) -> bool {
        self.channels.contains_key(topic)
    }

    /// A message of another schema than trackdrop's own (Foxglove's well-known ones, in
    /// protobuf), published at `publish_time_ns` on the stack's clock as the message it was
    /// made from: its channel is added with `schema` on its first message, which must have one
    /// (see `has_channel`).
    pub fn foreign(
        &mut self,
        topic: &str,
        schema: Option<&ChannelSchema>,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let channel_id = match (self.channels.get(topic), schema) {
            (Some((id, _)), _) => *id,
            (None, Some(schema)) => self.add_channel(topic, schema)?,
            (None, None) => {
                return Err(RecordError::NoSchema {
                    topic: topic.to_owned(),
                })
            }
        };
        self.write_on(channel_id, topic, log_time_ns, publish_time_ns, data)
    }

    fn write(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: Option<&str>,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let channel_id = self.channel(topic, schema_name, schema)?;
        self.write_on(channel_id, topic, log_time_ns, publish_time_ns, data)
    }

    fn write_on(
        &mut self,
        channel_id: u16,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let sequence = self.channels.get_mut(topic).map_or(0, |(_, next)| {
            *next = next.wrapping_add(1);
            *next - 1
        });
        self.mcap.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: log_time_ns,
                publish_time: publish_time_ns,
            },
            data,
        )?;
        self.written_bytes += data.len() as u64;
        Ok(())
    }

    /// One bus message on `topic`, which carries `M`.
    pub fn message<M: Message>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        message: &M,
    ) -> Result<(), RecordError> {
        let data = serde_json::to_vec(message).map_err(|source| RecordError::Encode {
            type_name: M::TYPE_NAME,
            source,
        })?;
        self.write(
            topic,
            M::TYPE_NAME,
            None,
            log_time_ns,
            message.header().stamp_ns,
            &data,
        )
    }

    /// A camera frame's header (every frame, so latency and drops can be read from the log).
    pub fn frame(&mut self, log_time_ns: u64, header: &FrameHeader) -> Result<(), RecordError> {
        let data = serde_json::to_vec(header).map_err(|source| RecordError::Encode {
            type_name: "trackdrop::FrameHeader",
            source,
        })?;
        self.write(
            FRAME_TOPIC,
            "trackdrop::FrameHeader",
            None,
            log_time_ns,
            header.header.stamp_ns,
            &data,
        )
    }

    /// A JPEG of the frame captured at `stamp_ns`.
    pub fn jpeg(
        &mut self,
        log_time_ns: u64,
        stamp_ns: u64,
        jpeg: &[u8],
    ) -> Result<(), RecordError> {
        let image = CompressedImage {
            timestamp: FoxgloveTime {
                sec: stamp_ns / 1_000_000_000,
                nsec: stamp_ns % 1_000_000_000,
            },
            frame_id: "camera",
            data: base64::engine::general_purpose::STANDARD.encode(jpeg),
            format: "jpeg",
        };
        let data = serde_json::to_vec(&image).map_err(|source| RecordError::Encode {
            type_name: "foxglove.CompressedImage",
            source,
        })?;
        self.write(
            IMAGE_TOPIC,
            "foxglove.CompressedImage",
            Some(COMPRESSED_IMAGE_SCHEMA),
            log_time_ns,
            stamp_ns,
            &data,
        )
    }

    /// Closes the open chunk and hands it to the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        Ok(self.mcap.flush()?)
    }

    /// Writes the summary and the footer, and hands back the stream.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.mcap.finish()?;
        Ok(self.mcap.into_inner())
    }

    /// The stream as a crash would leave it: no summary, no footer.
    #[cfg(test)]
    pub(crate) fn into_unfinished(self) -> W {
        self.mcap.into_inner()
    }
}
