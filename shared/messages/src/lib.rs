//! The message catalogue of trackdrop: every type that travels between services.
//!
//! Each message is a plain-old-data `#[repr(C)]` struct of fixed capacity, so iceoryx2 can place
//! it in shared memory as it is (`ZeroCopySend`, with the `iceoryx2` feature), and each also
//! serializes with serde + bincode for Zenoh links ([`wire`]). Every message starts with a [`Header`]: the monotonic source
//! timestamp, a per-publisher sequence number and the producing service's name.
//!
//! Units are SI and angles radians; frames are named in the field names (`position_ned_m`).
//! The topic names, rates, producers and consumers are listed in `docs/messages.md`.

mod bounded;
mod camera;
mod commands;
mod diagnostics;
mod fixed_str;
mod header;
mod health;
mod log;
mod operator;
mod payload;
mod perception;
mod state;
mod topic;
mod tracks;
mod truth;
pub mod wire;

pub use bounded::BoundedVec;
pub use camera::{CameraThumbnail, FrameError, FrameHeader, PixelEncoding, MAX_THUMBNAIL_BYTES};
pub use commands::{
    GimbalMode, GimbalRateCommand, GuidanceSetpoint, PlannerState, RefusalReason, ReleaseCommand,
    ReleasePlan, SetpointKind,
};
pub use diagnostics::Ping;
pub use fixed_str::{FixedStr, FixedStrError, Name};
pub use header::Header;
pub use health::{
    Counters, EventKind, Health, Heartbeat, Reason, RejectionCount, ServiceEvent, ServiceHealth,
    ServiceState, SupervisedState, MAX_REJECTION_REASONS, MAX_SUPERVISED_SERVICES,
};
pub use log::{LogLevel, LogLine};
pub use operator::{
    BenchTakeover, CredentialScheme, Credentials, OperatorAction, OperatorCommand, BENCH_GIMBAL,
};
pub use payload::{CommandAck, CommandOutcome, PayloadState, PayloadStatus, ReleaseEvidence};
pub use perception::{Detection, Detections, Observation, PlatformFeatures, MAX_DETECTIONS};
pub use state::{
    AltitudeSource, AutopilotKind, Battery, GeoPoint, GimbalState, GpsFix, LandedState, UavState,
    VehicleStatus,
};
pub use topic::{
    topics, visit_topic, FrameTopic, Topic, TopicVisitor, UnknownTopic, MESSAGE_TOPIC_NAMES,
};
pub use tracks::{Track, TrackStatus, Tracks, MAX_TRACKS};
pub use truth::{PayloadPhase, SimTruth};

#[cfg(feature = "iceoryx2")]
pub use iceoryx2::prelude::ZeroCopySend;

/// What iceoryx2 needs of a message to place it in shared memory; without the `iceoryx2`
/// feature (a ground station's build, Zenoh only) nothing.
#[cfg(feature = "iceoryx2")]
pub trait Shareable: ZeroCopySend {}
#[cfg(feature = "iceoryx2")]
impl<T: ZeroCopySend> Shareable for T {}
/// What iceoryx2 needs of a message to place it in shared memory; without the `iceoryx2`
/// feature (a ground station's build, Zenoh only) nothing.
#[cfg(not(feature = "iceoryx2"))]
pub trait Shareable {}
#[cfg(not(feature = "iceoryx2"))]
impl<T> Shareable for T {}

/// Version of the wire and shared-memory layout. Bump it on any change to a message's fields;
/// the golden-bytes tests in `wire` fail until the pinned bytes are renewed on purpose.
pub const SCHEMA_VERSION: u16 = 5;

/// A message that can travel on a topic: plain data, shareable in place, serializable.
pub trait Message:
    Shareable
    + Copy
    + core::fmt::Debug
    + Default
    + PartialEq
    + serde::Serialize
    + serde::de::DeserializeOwned
    + Send
    + 'static
{
    /// Stable type name, used as the iceoryx2 type name so that peers in other languages match.
    const TYPE_NAME: &'static str;

    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

/// Implements [`Message`] for structs whose first field is `header: Header`.
macro_rules! impl_message {
    ($($ty:ident),+ $(,)?) => {$(
        impl $crate::Message for $ty {
            const TYPE_NAME: &'static str = concat!("trackdrop::", stringify!($ty));
            fn header(&self) -> &$crate::Header { &self.header }
            fn header_mut(&mut self) -> &mut $crate::Header { &mut self.header }
        }
    )+};
}
pub(crate) use impl_message;
