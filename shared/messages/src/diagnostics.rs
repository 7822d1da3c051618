//! Messages for measuring the bus itself and for stand-in services.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, Header};

/// A 64-byte probe: the ticker sends it, the echo answers with the same body on another topic,
/// and the bus benchmark uses it as its small message.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Ping {
    pub header: Header,
    /// When the first sender sent it, so an answer tells the round-trip time.
    pub origin_ns: u64,
    /// `header.seq` of the ping an echo answers.
    pub origin_seq: u64,
}

impl_message!(Ping);
