//! Flight logs in MCAP. Every bus message is a JSON record on a channel named after its topic,
//! with the JSON Schema of its type generated from the type (`trackdrop-schema`: every
//! property typed, every one required), so Foxglove and Lichtblick show and complete the
//! fields; the wire schema itself is the metadata record `trackdrop.schema`;
//! camera frames are logged as their header on `camera/frame` and, at a lower rate, as JPEG on
//! `camera/image` (`foxglove.CompressedImage`). Log time is UTC (so viewers show the flight's
//! date); publish time is the message's own stamp on the stack's monotonic clock. JSON has no
//! NaN: non-finite floats are written as `null`, and [`decode`] reads them back as NaN.
//!
//! Chunks are zstd-compressed and closed at `chunk_bytes` or on `flush`, so a crash loses at
//! most the open chunk; the reader takes a file without its summary (a crashed recorder's) up
//! to its last whole chunk.

mod decode;
// Off for builds that only read logs (the fuzz targets), which need no OpenCV.
#[cfg(feature = "jpeg")]
mod jpeg;
mod read;
mod write;

pub use decode::decode;
#[cfg(feature = "jpeg")]
pub use jpeg::{frame_jpeg, Jpeg};
pub use read::{LogReader, ReadSummary};
pub use write::{ChannelSchema, LogWriter, SCHEMA_METADATA};

/// The channel of every camera frame's header.
pub const FRAME_TOPIC: &str = "camera/frame";
/// The channel of the JPEG thumbnails.
pub const IMAGE_TOPIC: &str = "camera/image";

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot open {path}: {source}")]
    Open {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("not an MCAP file (no MCAP magic at its start)")]
    NotMcap,
    #[error(transparent)]
    Schema(#[from] trackdrop_schema::SchemaError),
    #[error("the first message on {topic} came without its schema")]
    NoSchema { topic: String },
    #[error("cannot encode a {type_name} as JSON: {source}")]
    Encode {
        type_name: &'static str,
        source: serde_json::Error,
    },
}
