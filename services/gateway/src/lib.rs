//! The gateway: carries chosen topics between the on-board iceoryx2 bus and Zenoh, in both
//! directions, unchanged (headers included), under `trackdrop/<vehicle>/<topic>`.
//!
//! Each direction is a [`pump`] over two transports: the downlink (to the ground) waits on
//! iceoryx2 events, the uplink (from the ground) on Zenoh deliveries, each in its own thread.
//! Bytes from Zenoh that do not decode as the topic's message are counted as rejected and
//! dropped. Frames never pass: the frame topic is not routable.
//!
//! Beside the topics it serves the schema of every message (`trackdrop schema`) on a Zenoh
//! queryable, `trackdrop/<vehicle>/schema`, so that a client decodes them without our code;
//! and on `trackdrop/<vehicle>/view`, what Foxglove live needs of the configs the vehicle flies
//! (its geofence, its camera), read from the deploy the supervisor names.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use trackdrop_bus::zenoh::ZenohSettings;
use trackdrop_bus::{drain, OpenError, Publisher, Subscriber, Transport};
use trackdrop_messages::{visit_topic, Message, Topic, TopicVisitor, MESSAGE_TOPIC_NAMES};
use trackdrop_runtime::{Invalid, RunError, ServiceConfig, SharedCounters, StopFlag};

mod service;
mod thumbnail;
pub use service::run;
pub use thumbnail::ThumbnailConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// From the vehicle's bus to Zenoh.
    ToGround,
    /// From Zenoh onto the vehicle's bus.
    FromGround,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Route {
    pub topic: String,
    pub direction: Direction,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GatewayConfig {
    pub zenoh: ZenohSettings,
    pub routes: Vec<Route>,
    /// JPEG thumbnails of the camera to the ground (none without this table).
    pub thumbnails: Option<ThumbnailConfig>,
}

impl Default for GatewayConfig {
    /// What a ground station needs to watch and command a vehicle.
    fn default() -> Self {
        let route = |topic: &str, direction| Route {
            topic: topic.to_owned(),
            direction,
        };
        use Direction::*;
        Self {
            zenoh: ZenohSettings::default(),
            routes: vec![
                route("system/health", ToGround),
                route("system/service_event", ToGround),
                route("system/heartbeat", ToGround),
                route("system/log", ToGround),
                route("autopilot/uav_state", ToGround),
                route("autopilot/gimbal_state", ToGround),
                route("fusion/tracks", ToGround),
                route("planner/release_plan", ToGround),
                route("ground/operator_command", FromGround),
            ],
            thumbnails: None,
        }
    }
}

/// The key under the vehicle's prefix where the message schema is served.
pub const SCHEMA_KEY: &str = "schema";

/// What the ground may put on the vehicle's bus: operator commands (checked by the planner)
/// and diagnostics. Anything else from outside (release commands, gimbal rates, heartbeats
/// that would keep a hung service alive) would bypass the vehicle's own checks.
pub const FROM_GROUND_TOPICS: &[&str] = &["ground/operator_command", "diagnostics/ping"];

impl ServiceConfig for GatewayConfig {
    fn resolve(&mut self, base: &std::path::Path) {
        self.zenoh.resolve(base);
    }

    fn validate(&self) -> Result<(), Invalid> {
        self.zenoh.validate().map_err(|e| e.within("zenoh"))?;
        if let Some(t) = &self.thumbnails {
            t.validate().map_err(|e| e.within("thumbnails"))?;
        }
        let mut seen = std::collections::HashMap::new();
        for route in &self.routes {
            if route.direction == Direction::FromGround
                && !FROM_GROUND_TOPICS.contains(&route.topic.as_str())
            {
                return Err(Invalid::new(
                    "routes",
                    format!(
                        "`{}` may not come from the ground; allowed from_ground: {}",
                        route.topic,
                        FROM_GROUND_TOPICS.join(", ")
                    ),
                ));
            }
            if !MESSAGE_TOPIC_NAMES.contains(&route.topic.as_str()) {
                return Err(Invalid::new(
                    "routes",
                    format!(
                        "unknown topic `{}` (frames are never routed); known topics: {}",
                        route.topic,
                        MESSAGE_TOPIC_NAMES.join(", ")
                    ),
                ));
            }
            // Zenoh hands a session its own puts, so a topic routed both ways would loop.
            if let Some(previous) = seen.insert(route.topic.as_str(), route.direction) {
                return Err(Invalid::new(
                    "routes",
                    format!(
                        "`{}` is routed twice ({previous:?} and {:?}); a topic goes one way only",
                        route.topic, route.direction
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl GatewayConfig {
    pub fn topics(&self, direction: Direction) -> Vec<&str> {
        self.routes
            .iter()
            .filter(|r| r.direction == direction)
            .map(|r| r.topic.as_str())
            .collect()
    }
}

/// One topic carried from transport `A` to transport `B`.
trait Carry<A: Transport> {
    /// Forwards every waiting message; returns how many.
    fn carry(&mut self, counters: &SharedCounters) -> Result<usize, RunError>;
    fn waker(&self) -> &A::Waker;
}

struct TypedCarry<A: Transport, B: Transport, M: Message> {
    from: A::Subscriber<M>,
    to: B::Publisher<M>,
}

impl<A: Transport, B: Transport, M: Message> Carry<A> for TypedCarry<A, B, M> {
    fn carry(&mut self, counters: &SharedCounters) -> Result<usize, RunError> {
        let to = &mut self.to;
        let forward = |message: M| -> Result<(), RunError> {
            counters.received();
            to.send(&message)?;
            counters.published();
            Ok(())
        };
        drain(&mut self.from, forward, |e| counters.reject(e))
    }

    fn waker(&self) -> &A::Waker {
        self.from.waker()
    }
}

struct OpenCarry<'a, A, B> {
    from: &'a A,
    to: &'a B,
}

impl<'a, A: Transport + 'a, B: Transport + 'a> TopicVisitor for OpenCarry<'a, A, B> {
    type Output = Result<Box<dyn Carry<A> + 'a>, OpenError>;

    fn visit<M: Message>(self, topic: Topic<M>) -> Self::Output {
        Ok(Box::new(TypedCarry::<A, B, M> {
            from: self.from.subscriber(topic)?,
            to: self.to.publisher(topic)?,
        }))
    }
}

/// How long a pump waits for data before it looks at the stop flag again.
const STOP_CHECK: Duration = Duration::from_millis(100);

/// Carries `topics` from `from` to `to` until `stop` is raised, waiting on `from`'s events.
/// `on_idle` runs after every wake-up (the downlink's heartbeat).
pub fn pump<A: Transport, B: Transport>(
    from: &A,
    to: &B,
    topics: &[&str],
    counters: &SharedCounters,
    stop: &StopFlag,
    mut on_idle: impl FnMut() -> Result<Duration, RunError>,
) -> Result<(), RunError> {
    let mut carries = topics
        .iter()
        .map(|name| {
            visit_topic(name, OpenCarry { from, to })
                .map_err(|e| RunError::Failed(e.to_string()))?
                .map_err(RunError::from)
        })
        .collect::<Result<Vec<_>, _>>()?;
    while !stop.is_requested() {
        for carry in carries.iter_mut() {
            carry.carry(counters)?;
        }
        let max_wait = on_idle()?.min(STOP_CHECK);
        let wakers: Vec<&A::Waker> = carries.iter().map(|c| c.waker()).collect();
        if wakers.is_empty() {
            std::thread::sleep(max_wait);
        } else {
            from.wait_any(&wakers, max_wait)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(routes: &[(&str, Direction)]) -> GatewayConfig {
        GatewayConfig {
            routes: routes
                .iter()
                .map(|(topic, direction)| Route {
                    topic: topic.to_string(),
                    direction: *direction,
                })
                .collect(),
            ..Default::default()
        }
    }

    #[test]
    fn the_default_routes_pass_the_checks_and_carry_what_a_ground_station_needs() {
        let config = GatewayConfig::default();
        assert_eq!(config.validate(), Ok(()));
        let to_ground: Vec<&str> = config
            .routes
            .iter()
            .filter(|r| r.direction == Direction::ToGround)
            .map(|r| r.topic.as_str())
            .collect();
        for needed in ["system/health", "autopilot/uav_state", "fusion/tracks"] {
            assert!(to_ground.contains(&needed), "{needed} is not routed");
        }
        let from_ground: Vec<&str> = config
            .routes
            .iter()
            .filter(|r| r.direction == Direction::FromGround)
            .map(|r| r.topic.as_str())
            .collect();
        assert_eq!(from_ground, ["ground/operator_command"]);
    }

    #[test]
    fn a_release_command_from_the_ground_is_refused() {
        let err = config(&[("planner/release_command", Direction::FromGround)])
            .validate()
            .unwrap_err()
            .to_string();
        assert!(err.contains("may not come from the ground"), "{err}");
    }

    #[test]
    fn a_topic_routed_both_ways_is_refused() {
        let err = config(&[
            ("diagnostics/ping", Direction::ToGround),
            ("diagnostics/ping", Direction::FromGround),
        ])
        .validate()
        .unwrap_err()
        .to_string();
        assert!(err.contains("routed twice"), "{err}");
    }

    #[test]
    fn frames_are_never_routed() {
        let err = config(&[("camera/frame", Direction::ToGround)])
            .validate()
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown topic"), "{err}");
    }
}
