//! Typed topics: a topic's name and its message type travel together, so a publisher and a
//! subscriber of one topic cannot disagree on the type.

use core::marker::PhantomData;

use crate::*;

/// A topic that carries messages of type `M`.
pub struct Topic<M> {
    name: &'static str,
    _message: PhantomData<fn() -> M>,
}

impl<M> Topic<M> {
    pub const fn new(name: &'static str) -> Self {
        Self {
            name,
            _message: PhantomData,
        }
    }

    pub const fn name(&self) -> &'static str {
        self.name
    }
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Topic<M> {}

impl<M> core::fmt::Debug for Topic<M> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Topic({})", self.name)
    }
}

/// The camera topic: a [`FrameHeader`] and a pixel slice of dynamic length.
#[derive(Debug, Clone, Copy)]
pub struct FrameTopic {
    name: &'static str,
}

impl FrameTopic {
    pub const fn new(name: &'static str) -> Self {
        Self { name }
    }

    pub const fn name(&self) -> &'static str {
        self.name
    }
}

/// Every topic of the stack. Rates, producers and consumers: docs/messages.md.
pub mod topics {
    use super::*;

    pub const CAMERA_FRAME: FrameTopic = FrameTopic::new("camera/frame");
    /// JPEG thumbnails for the ground, made by the gateway.
    pub const CAMERA_THUMBNAIL: Topic<CameraThumbnail> = Topic::new("camera/thumbnail");
    pub const DETECTIONS: Topic<Detections> = Topic::new("detector/detections");
    pub const UAV_STATE: Topic<UavState> = Topic::new("autopilot/uav_state");
    pub const GIMBAL_STATE: Topic<GimbalState> = Topic::new("autopilot/gimbal_state");
    pub const VEHICLE_STATUS: Topic<VehicleStatus> = Topic::new("autopilot/vehicle_status");
    pub const COMMAND_ACK: Topic<CommandAck> = Topic::new("autopilot/command_ack");
    pub const PAYLOAD: Topic<PayloadStatus> = Topic::new("autopilot/payload");
    pub const OBSERVATIONS: Topic<Observation> = Topic::new("geolocator/observations");
    pub const TRACKS: Topic<Tracks> = Topic::new("fusion/tracks");
    pub const GIMBAL_RATE_COMMAND: Topic<GimbalRateCommand> = Topic::new("gimbal/rate_command");
    pub const GUIDANCE_SETPOINT: Topic<GuidanceSetpoint> = Topic::new("planner/guidance");
    pub const RELEASE_PLAN: Topic<ReleasePlan> = Topic::new("planner/release_plan");
    pub const RELEASE_COMMAND: Topic<ReleaseCommand> = Topic::new("planner/release_command");
    pub const OPERATOR_COMMAND: Topic<OperatorCommand> = Topic::new("ground/operator_command");
    /// `trackdrop actuate` on the vehicle: a signed bench release, and which service it has
    /// taken over. The gateway never takes these from the ground.
    pub const BENCH_RELEASE: Topic<OperatorCommand> = Topic::new("bench/release");
    pub const BENCH_TAKEOVER: Topic<BenchTakeover> = Topic::new("bench/takeover");
    pub const HEARTBEAT: Topic<Heartbeat> = Topic::new("system/heartbeat");
    pub const HEALTH: Topic<Health> = Topic::new("system/health");
    pub const SERVICE_EVENT: Topic<ServiceEvent> = Topic::new("system/service_event");
    /// Every service's log lines at `info` and above.
    pub const LOG: Topic<LogLine> = Topic::new("system/log");
    pub const PING: Topic<Ping> = Topic::new("diagnostics/ping");
    pub const PONG: Topic<Ping> = Topic::new("diagnostics/pong");
    /// The simulator's ground truth, for evaluation and tests only.
    pub const SIM_TRUTH: Topic<SimTruth> = Topic::new("sim/truth");
}

/// Something done with a topic whose type is only known at run time by its name (the gateway's
/// routes come from a config file).
pub trait TopicVisitor {
    type Output;
    fn visit<M: Message>(self, topic: Topic<M>) -> Self::Output;
}

/// The name is not one of [`topics`]' message topics (the frame topic is not visitable: frames
/// never leave the vehicle raw).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown topic `{name}`; known topics: {}", MESSAGE_TOPIC_NAMES.join(", "))]
pub struct UnknownTopic {
    pub name: String,
}

macro_rules! message_topics {
    ($($topic:ident),+ $(,)?) => {
        /// Names of every message topic, for validating configs and for docs.
        pub const MESSAGE_TOPIC_NAMES: &[&str] = &[$(topics::$topic.name()),+];

        /// Calls `visitor` with the typed topic called `name`.
        pub fn visit_topic<V: TopicVisitor>(name: &str, visitor: V) -> Result<V::Output, UnknownTopic> {
            $(if name == topics::$topic.name() {
                return Ok(visitor.visit(topics::$topic));
            })+
            Err(UnknownTopic { name: name.to_owned() })
        }
    };
}

message_topics!(
    CAMERA_THUMBNAIL,
    DETECTIONS,
    UAV_STATE,
    GIMBAL_STATE,
    VEHICLE_STATUS,
    COMMAND_ACK,
    PAYLOAD,
    OBSERVATIONS,
    TRACKS,
    GIMBAL_RATE_COMMAND,
    GUIDANCE_SETPOINT,
    RELEASE_PLAN,
    RELEASE_COMMAND,
    OPERATOR_COMMAND,
    BENCH_RELEASE,
    BENCH_TAKEOVER,
    HEARTBEAT,
    HEALTH,
    SERVICE_EVENT,
    LOG,
    PING,
    PONG,
    SIM_TRUTH,
);

#[cfg(test)]
mod tests {
    use super::*;

    struct TypeNameOf;
    impl TopicVisitor for TypeNameOf {
        type Output = &'static str;
        fn visit<M: Message>(self, _: Topic<M>) -> &'static str {
            M::TYPE_NAME
        }
    }

    #[test]
    fn every_listed_topic_name_resolves_to_its_type() {
        for name in MESSAGE_TOPIC_NAMES {
            assert!(visit_topic(name, TypeNameOf).is_ok(), "{name}");
        }
        assert_eq!(
            visit_topic("fusion/tracks", TypeNameOf),
            Ok("trackdrop::Tracks")
        );
    }

    #[test]
    fn topic_names_are_unique() {
        let mut names = MESSAGE_TOPIC_NAMES.to_vec();
        names.push(topics::CAMERA_FRAME.name());
        let count = names.len();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), count);
    }

    #[test]
    fn unknown_topic_lists_the_known_ones() {
        let err = visit_topic("fusion/trakcs", TypeNameOf).unwrap_err();
        assert!(err.to_string().contains("fusion/tracks"));
    }
}
