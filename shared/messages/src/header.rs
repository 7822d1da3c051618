#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::Name;

/// Leads every message.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Header {
    /// When the data was true, on the stack's monotonic clock (sim time in simulation), in ns.
    /// A camera frame carries its capture time here, not its publish time.
    pub stamp_ns: u64,
    /// Per publisher, starting at 0 and increasing by one per message; gaps mean losses.
    pub seq: u64,
    /// The producing service instance, as named in the deploy file.
    pub source: Name,
}
