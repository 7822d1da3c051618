//! Commands from the operator on the ground station. Those that can lead to a release carry
//! credentials; the vehicle checks them before it acts (see docs/security.md).

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, BoundedVec, Header};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum OperatorAction {
    /// Allow a release on `target_track_id` until `expires_unix_ms`.
    #[default]
    Authorize,
    /// Withdraw every authorization now. Abort always wins.
    Abort,
    /// Release the payload now, on the ground, to bench-test the gripper (`trackdrop
    /// actuate release`): on the vehicle's own bus only, never from the ground station, and
    /// refused while the vehicle is armed.
    BenchRelease,
}

/// `trackdrop actuate` drives `what` ("gimbal" or "guidance") until `until_ns` (the stack's
/// clock): the service that normally does yields until then and says so.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct BenchTakeover {
    pub header: Header,
    pub what: crate::Name,
    pub until_ns: u64,
}

/// What `trackdrop actuate` calls the gimbal in its takeover.
pub const BENCH_GIMBAL: &str = "gimbal";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum CredentialScheme {
    /// No credentials: refused for any action that can lead to a release.
    #[default]
    Unsigned,
    /// Ed25519 signature over the command's signed fields.
    Ed25519,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Credentials {
    pub scheme: CredentialScheme,
    /// Which configured operator key signed it.
    pub key_id: u32,
    pub signature: BoundedVec<u8, 64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct OperatorCommand {
    pub header: Header,
    pub action: OperatorAction,
    pub target_track_id: u32,
    /// Never reused by one key: a recorded command cannot be replayed.
    pub nonce: u64,
    /// Wall-clock expiry, as the ground station and the vehicle share UTC, not a monotonic clock.
    pub expires_unix_ms: u64,
    pub credentials: Credentials,
}

impl_message!(OperatorCommand, BenchTakeover);
