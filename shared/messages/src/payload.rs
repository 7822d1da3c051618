//! What the autopilot did with the bridge's commands, and where the payload is: for the
//! operator, the flight log and `trackdrop report`.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, FixedStr, Header};

/// A command's end: the autopilot's COMMAND_ACK result, or why none came.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum CommandOutcome {
    #[default]
    Accepted,
    TemporarilyRejected,
    Denied,
    Unsupported,
    Failed,
    /// The autopilot is carrying it out; a final answer follows (PX4's gripper).
    InProgress,
    Cancelled,
    /// A result this build does not know.
    Other,
    /// Sent, and every retry went unanswered.
    NoAnswer,
    /// Not sent (or not again): past its validity.
    TooLate,
}

/// One command's outcome, published when it is known.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct CommandAck {
    pub header: Header,
    /// What the bridge calls it ("release", "set GUIDED", a stream's message name: the longest,
    /// GIMBAL_DEVICE_ATTITUDE_STATUS, is 29 bytes).
    pub what: FixedStr<32>,
    pub outcome: CommandOutcome,
    /// Times it was sent.
    pub attempts: u32,
}

/// Where the payload is, as far as the companion can know.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum PayloadState {
    #[default]
    Held,
    /// The release command went out; no answer yet.
    ReleaseSent,
    /// The autopilot accepted the release (it may still be opening).
    ReleaseAccepted,
    /// Refused, unanswered or too late: still held, as far as the autopilot said.
    ReleaseFailed,
    /// The autopilot reported the payload let go.
    Released,
}

/// How the release was seen to happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum ReleaseEvidence {
    #[default]
    None,
    /// ArduPilot's STATUSTEXT "Gripper load released".
    StatusText,
    /// The release servo's output reached the release pulse width (SERVO_OUTPUT_RAW).
    ServoOutput,
    /// The final ACCEPTED after IN_PROGRESS: PX4's gripper is done once its `PD_GRIPPER_TO`
    /// has passed (it does not sense the load; the servo moved at the command).
    FinalAck,
}

/// The payload's state with the times (companion clock, 0: not yet) of each step of its release.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct PayloadStatus {
    pub header: Header,
    pub state: PayloadState,
    /// The planner's release command's stamp, and the track and plan it was for.
    pub requested_ns: u64,
    pub track_id: u32,
    pub plan_seq: u64,
    /// The first send.
    pub sent_ns: u64,
    pub answered_ns: u64,
    pub outcome: CommandOutcome,
    pub released_ns: u64,
    pub evidence: ReleaseEvidence,
}

impl_message!(CommandAck, PayloadStatus);
