//! The encoding of messages on links that are not shared memory (Zenoh, Unix sockets, logs).
//!
//! A payload is an 8-byte envelope followed by the bincode 2 body:
//!
//! | bytes | field |
//! |-------|-------|
//! | 0..2  | [`SCHEMA_VERSION`], u16 little-endian |
//! | 2..6  | FNV-1a 32 of the message's `TYPE_NAME`, u32 little-endian |
//! | 6..8  | reserved, zero |
//! | 8..   | bincode 2, little-endian fixed-width integers, serde field order |
//!
//! The envelope makes a payload from another schema version or of another type fail loudly
//! instead of decoding into nonsense. Decoding never panics and never allocates more than
//! [`MAX_PAYLOAD_BYTES`], whatever the bytes.

use crate::{FrameHeader, Message, SCHEMA_VERSION};

pub const ENVELOPE_BYTES: usize = 8;
/// Larger payloads are refused before decoding.
pub const MAX_PAYLOAD_BYTES: usize = 64 * 1024;

const fn config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
        .with_limit::<MAX_PAYLOAD_BYTES>()
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("payload of {len} bytes is shorter than the {ENVELOPE_BYTES}-byte envelope")]
    TooShort { len: usize },
    #[error("payload of {len} bytes exceeds the limit of {MAX_PAYLOAD_BYTES}")]
    TooLong { len: usize },
    #[error("schema version {found}, this build speaks {SCHEMA_VERSION}")]
    SchemaVersion { found: u16 },
    #[error("payload is a different message type (fingerprint {found:#010x}, expected {expected:#010x} for {type_name})")]
    WrongType {
        found: u32,
        expected: u32,
        type_name: &'static str,
    },
    #[error("malformed {type_name} body: {reason}")]
    Body {
        type_name: &'static str,
        reason: String,
    },
    #[error("{trailing} trailing bytes after a {type_name}")]
    TrailingBytes {
        type_name: &'static str,
        trailing: usize,
    },
}

/// A camera frame off shared memory: a u32 little-endian length, the encoded [`FrameHeader`]
/// of that length, then the pixels. Frames are the one payload allowed past
/// [`MAX_PAYLOAD_BYTES`].
pub fn encode_frame(header: &FrameHeader, pixels: &[u8]) -> Result<Vec<u8>, EncodeError> {
    let encoded = encode(header)?;
    let mut out = Vec::with_capacity(4 + encoded.len() + pixels.len());
    out.extend_from_slice(&(encoded.len() as u32).to_le_bytes());
    out.extend_from_slice(&encoded);
    out.extend_from_slice(pixels);
    Ok(out)
}

/// Splits a payload made by [`encode_frame`]; the caller checks the pixels against the header.
pub fn decode_frame(payload: &[u8]) -> Result<(FrameHeader, &[u8]), DecodeError> {
    let Some((len, rest)) = payload.split_first_chunk::<4>() else {
        return Err(DecodeError::TooShort { len: payload.len() });
    };
    let len = u32::from_le_bytes(*len) as usize;
    if len > rest.len() {
        return Err(DecodeError::TooShort { len: rest.len() });
    }
    let (header, pixels) = rest.split_at(len);
    Ok((decode(header)?, pixels))
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot encode {type_name}: {reason}")]
pub struct EncodeError {
    pub type_name: &'static str,
    pub reason: String,
}

/// What a payload of this encoding is, as a Zenoh sample's encoding says it (its MIME type,
/// then the schema's name for the type and the schema version): a client that has the schema
/// the vehicle serves needs nothing else to decode it.
pub const ENCODING: &str = "trackdrop/bincode";

/// `trackdrop/bincode;<Type>;v<SCHEMA_VERSION>`, `<Type>` as the schema names it (the type's
/// name without the `trackdrop::` of its fingerprint).
pub fn encoding_of<M: Message>() -> String {
    format!("{ENCODING};{};v{SCHEMA_VERSION}", schema_name(M::TYPE_NAME))
}

/// A camera frame's ([`encode_frame`]): the header's type, as for a message.
pub fn frame_encoding() -> String {
    format!("{ENCODING}-frame;FrameHeader;v{SCHEMA_VERSION}")
}

/// A message type's name in the schema: `Tracks` for `trackdrop::Tracks`.
pub fn schema_name(type_name: &str) -> &str {
    type_name.strip_prefix("trackdrop::").unwrap_or(type_name)
}

/// FNV-1a, 32 bits: a stable fingerprint of a type name.
pub const fn type_fingerprint(type_name: &str) -> u32 {
    let bytes = type_name.as_bytes();
    let mut hash: u32 = 0x811c_9dc5;
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u32;
        hash = hash.wrapping_mul(0x0100_0193);
        i += 1;
    }
    hash
}

pub fn encode<M: Message>(message: &M) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(ENVELOPE_BYTES + core::mem::size_of::<M>());
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.extend_from_slice(&type_fingerprint(M::TYPE_NAME).to_le_bytes());
    out.extend_from_slice(&[0, 0]);
    bincode::serde::encode_into_std_write(message, &mut out, config()).map_err(|e| {
        EncodeError {
            type_name: M::TYPE_NAME,
            reason: e.to_string(),
        }
    })?;
    Ok(out)
}

pub fn decode<M: Message>(payload: &[u8]) -> Result<M, DecodeError> {
    let len = payload.len();
    if len < ENVELOPE_BYTES {
        return Err(DecodeError::TooShort { len });
    }
    if len > MAX_PAYLOAD_BYTES {
        return Err(DecodeError::TooLong { len });
    }
    let version = u16::from_le_bytes([payload[0], payload[1]]);
    if version != SCHEMA_VERSION {
        return Err(DecodeError::SchemaVersion { found: version });
    }
    let found = u32::from_le_bytes([payload[2], payload[3], payload[4], payload[5]]);
    let expected = type_fingerprint(M::TYPE_NAME);
    if found != expected {
        return Err(DecodeError::WrongType {
            found,
            expected,
            type_name: M::TYPE_NAME,
        });
    }
    let body = &payload[ENVELOPE_BYTES..];
    let (message, used): (M, usize) =
        bincode::serde::decode_from_slice(body, config()).map_err(|e| DecodeError::Body {
            type_name: M::TYPE_NAME,
            reason: e.to_string(),
        })?;
    if used != body.len() {
        return Err(DecodeError::TrailingBytes {
            type_name: M::TYPE_NAME,
            trailing: body.len() - used,
        });
    }
    Ok(message)
}

#[cfg(test)]
mod tests;
