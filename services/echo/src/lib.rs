//! A stand-in service: answers every [`Ping`] on the pong topic with the ping's origin, so the
//! sender can time the round trip. Pings older than `max_age_ms` or out of order are dropped
//! and counted as stale, as every real service does with its inputs.

use std::collections::HashMap;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, Name, Ping, ServiceState};
use trackdrop_runtime::{RunError, ServiceConfig, ServiceNode};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EchoConfig {
    /// Pings older than this are not answered.
    pub max_age_ms: u64,
}

impl Default for EchoConfig {
    fn default() -> Self {
        Self { max_age_ms: 500 }
    }
}

impl ServiceConfig for EchoConfig {}

/// Remembers the last sequence number per sender to spot repeats and reordering.
#[derive(Debug, Default)]
struct Freshness {
    last_seq: HashMap<Name, u64>,
}

impl Freshness {
    fn accept(&mut self, ping: &Ping, now_ns: u64, max_age_ns: u64) -> bool {
        if now_ns.saturating_sub(ping.header.stamp_ns) > max_age_ns {
            return false;
        }
        match self.last_seq.insert(ping.header.source, ping.header.seq) {
            // A restarted sender starts again at 0: accept it as a new stream.
            Some(last) if ping.header.seq <= last && ping.header.seq != 0 => {
                self.last_seq.insert(ping.header.source, last);
                false
            }
            _ => true,
        }
    }
}

pub fn run<T: Transport>(node: &mut ServiceNode<T>, config: &EchoConfig) -> Result<(), RunError> {
    let mut pings = node.subscriber(topics::PING)?;
    let mut pongs = node.outbox(topics::PONG)?;
    let max_age_ns = config.max_age_ms * 1_000_000;
    let mut freshness = Freshness::default();
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        let mut answers = Vec::new();
        let now = node.now_ns();
        node.drain(&mut pings, |ping| {
            if freshness.accept(&ping, now, max_age_ns) {
                answers.push(Ping {
                    origin_ns: ping.origin_ns,
                    origin_seq: ping.header.seq,
                    ..Default::default()
                });
            } else {
                node.counters().stale();
            }
        })?;
        for answer in answers {
            pongs.publish(now, answer)?;
        }
        node.keep_alive()?;
        node.wait(&[pings.waker()], Duration::from_millis(100))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use trackdrop_messages::Header;

    fn ping(seq: u64, stamp_ns: u64) -> Ping {
        Ping {
            header: Header {
                stamp_ns,
                seq,
                source: Name::new("ticker").unwrap(),
            },
            ..Default::default()
        }
    }

    #[test]
    fn old_pings_are_stale() {
        let mut freshness = Freshness::default();
        assert!(!freshness.accept(&ping(1, 0), 2_000, 1_000));
        assert!(freshness.accept(&ping(1, 1_500), 2_000, 1_000));
    }

    #[test]
    fn repeated_or_reordered_pings_are_stale_but_a_restart_is_not() {
        let mut freshness = Freshness::default();
        assert!(freshness.accept(&ping(5, 10), 10, 1_000));
        assert!(!freshness.accept(&ping(5, 10), 10, 1_000));
        assert!(!freshness.accept(&ping(3, 10), 10, 1_000));
        assert!(freshness.accept(&ping(6, 10), 10, 1_000));
        assert!(freshness.accept(&ping(0, 10), 10, 1_000));
        assert!(freshness.accept(&ping(1, 10), 10, 1_000));
    }
}
