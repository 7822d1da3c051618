//! The layout of every message, traced from the Rust types themselves (serde-reflection), so
//! that what a client is told is what the encoder writes: field order, each field's type and
//! width, every enum with every value and its tag. Three things are made from it:
//!
//! - the [`Schema`] document the vehicle serves on Zenoh (`trackdrop/<vehicle>/schema`) and
//!   the recorder writes into the flight log: with it and the wire rules it states, a client
//!   decodes any topic without trackdrop's code;
//! - the generated tables of docs/messages.md ([`markdown`]), which a test keeps current;
//! - a JSON Schema per type ([`json_schema`]) for the flight log's JSON channels.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_reflection::{Registry, Tracer, TracerConfig};
use trackdrop_messages::{
    visit_topic, wire, AltitudeSource, AutopilotKind, CommandOutcome, CredentialScheme, EventKind,
    FrameHeader, GimbalMode, GpsFix, LandedState, LogLevel, Message, OperatorAction, PayloadPhase,
    PayloadState, PixelEncoding, PlannerState, RefusalReason, ReleaseEvidence, ServiceState,
    SetpointKind, SupervisedState, Topic, TopicVisitor, TrackStatus, MESSAGE_TOPIC_NAMES,
    SCHEMA_VERSION,
};

pub mod json_schema;
pub mod markdown;

pub use serde_reflection::{ContainerFormat, Format, Named, VariantFormat};

#[derive(Debug, Clone, thiserror::Error)]
pub enum SchemaError {
    /// Kept as text: the tracer's error holds formats that cannot cross threads.
    #[error("cannot trace the message types: {0}")]
    Trace(String),
    #[error(transparent)]
    Topic(#[from] trackdrop_messages::UnknownTopic),
}

/// Everything a client needs to decode the vehicle's topics.
#[derive(Debug, Clone, Serialize)]
pub struct Schema {
    /// The MIME part of every sample's encoding (`trackdrop/bincode;<Type>;v<N>`).
    pub encoding: &'static str,
    pub schema_version: u16,
    pub wire: WireRules,
    /// Each message topic and the type it carries (a name in `types`).
    pub topics: BTreeMap<&'static str, String>,
    /// Every container type by name, in serde-reflection's format: a struct's fields in their
    /// order on the wire, an enum's variants by tag.
    pub types: Registry,
}

/// How serde-reflection's formats become bytes on this link (bincode 2, fixed-width
/// integers), stated so that a decoder needs no other document.
#[derive(Debug, Clone, Serialize)]
pub struct WireRules {
    pub byte_order: &'static str,
    /// Before each body: its fields in order.
    pub envelope: [Named<Format>; 3],
    /// Of the name `trackdrop::<Type>`.
    pub type_fingerprint: &'static str,
    pub enum_tag: Format,
    /// Before a `SEQ`, `STR` or `BYTES`: the number of items (of bytes for the last two).
    pub length: Format,
    pub option_tag: Format,
    pub bool: &'static str,
    /// A `TUPLEARRAY`, a `TUPLE` and a `STRUCT`: their items one after the other, no length.
    pub fixed: &'static str,
}

impl Default for WireRules {
    fn default() -> Self {
        let named = |name: &str, value| Named {
            name: name.to_owned(),
            value,
        };
        Self {
            byte_order: "little-endian",
            envelope: [
                named("schema_version", Format::U16),
                named("type_fingerprint", Format::U32),
                named("reserved", Format::U16),
            ],
            type_fingerprint: "FNV-1a 32",
            enum_tag: Format::U32,
            length: Format::U64,
            option_tag: Format::U8,
            bool: "one byte, 0 or 1",
            fixed: "items in order, no length",
        }
    }
}

impl Schema {
    /// Traced afresh: cheap (milliseconds), so each user builds its own.
    pub fn traced() -> Result<Self, SchemaError> {
        let mut tracer = Tracer::new(TracerConfig::default());
        let mut topics = BTreeMap::new();
        for name in MESSAGE_TOPIC_NAMES {
            topics.insert(*name, visit_topic(name, Trace(&mut tracer))??);
        }
        // The camera's header travels with the frames, not alone on a topic.
        tracer.trace_simple_type::<FrameHeader>()?;
        trace_enums(&mut tracer)?;
        Ok(Self {
            encoding: wire::ENCODING,
            schema_version: SCHEMA_VERSION,
            wire: WireRules::default(),
            topics,
            types: tracer.registry()?,
        })
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a schema is plain data")
    }
}

impl From<serde_reflection::Error> for SchemaError {
    fn from(e: serde_reflection::Error) -> Self {
        Self::Trace(e.to_string())
    }
}

/// The schema as text, made once per process: its JSON and each type's JSON Schema. Every
/// log file a recorder opens, the gateway and the ground's live server take it from here.
#[derive(Debug)]
pub struct Rendered {
    pub json: String,
    /// By the type's name in the schema.
    pub json_schemas: BTreeMap<String, String>,
}

pub fn rendered() -> Result<&'static Rendered, SchemaError> {
    static RENDERED: std::sync::OnceLock<Result<Rendered, SchemaError>> =
        std::sync::OnceLock::new();
    RENDERED
        .get_or_init(|| {
            let schema = Schema::traced()?;
            Ok(Rendered {
                json: schema.to_json(),
                json_schemas: json_schema::all(&schema),
            })
        })
        .as_ref()
        .map_err(Clone::clone)
}

struct Trace<'a>(&'a mut Tracer);

impl TopicVisitor for Trace<'_> {
    type Output = Result<String, SchemaError>;

    fn visit<M: Message>(self, _: Topic<M>) -> Self::Output {
        self.0.trace_simple_type::<M>()?;
        Ok(wire::schema_name(M::TYPE_NAME).to_owned())
    }
}

/// The tracer meets only an enum's first variant inside a struct; traced on its own it
/// walks them all. A new enum left out here fails [`Schema::traced`] (missing variants).
fn trace_enums(tracer: &mut Tracer) -> Result<(), SchemaError> {
    tracer.trace_simple_type::<PixelEncoding>()?;
    tracer.trace_simple_type::<GimbalMode>()?;
    tracer.trace_simple_type::<SetpointKind>()?;
    tracer.trace_simple_type::<PlannerState>()?;
    tracer.trace_simple_type::<RefusalReason>()?;
    tracer.trace_simple_type::<ServiceState>()?;
    tracer.trace_simple_type::<SupervisedState>()?;
    tracer.trace_simple_type::<EventKind>()?;
    tracer.trace_simple_type::<OperatorAction>()?;
    tracer.trace_simple_type::<CredentialScheme>()?;
    tracer.trace_simple_type::<CommandOutcome>()?;
    tracer.trace_simple_type::<PayloadState>()?;
    tracer.trace_simple_type::<ReleaseEvidence>()?;
    tracer.trace_simple_type::<AltitudeSource>()?;
    tracer.trace_simple_type::<AutopilotKind>()?;
    tracer.trace_simple_type::<LandedState>()?;
    tracer.trace_simple_type::<GpsFix>()?;
    tracer.trace_simple_type::<TrackStatus>()?;
    tracer.trace_simple_type::<PayloadPhase>()?;
    tracer.trace_simple_type::<LogLevel>()?;
    Ok(())
}

#[cfg(test)]
mod tests;
