//! A stand-in service: sends a [`Ping`] at a fixed rate and measures the round trip to whoever
//! answers on the pong topic (the echo). It reports itself degraded while no answer comes, so
//! the supervisor's table shows a broken peer.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, Ping, ServiceState};
use trackdrop_runtime::{
    require_positive, require_rate, Invalid, RunError, ServiceConfig, ServiceNode,
};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TickerConfig {
    pub rate_hz: f64,
    /// Without an answer for this long, the ticker reports itself degraded.
    pub answer_timeout_s: f64,
}

impl Default for TickerConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            answer_timeout_s: 1.0,
        }
    }
}

impl ServiceConfig for TickerConfig {
    fn validate(&self) -> Result<(), Invalid> {
        require_rate("rate_hz", self.rate_hz, 10_000.0)?;
        require_positive(&[("answer_timeout_s", self.answer_timeout_s)])
    }
}

/// Round trips seen so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RoundTrips {
    pub count: u64,
    pub last_ns: u64,
    pub max_ns: u64,
}

pub fn run<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &TickerConfig,
) -> Result<RoundTrips, RunError> {
    let mut pings = node.outbox(topics::PING)?;
    let mut pongs = node.subscriber(topics::PONG)?;
    let period_ns = (1e9 / config.rate_hz) as u64;
    let timeout_ns = (config.answer_timeout_s * 1e9) as u64;
    let mut next_ping_ns = node.now_ns();
    let mut last_answer_ns = node.now_ns();
    let mut trips = RoundTrips::default();
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        let now = node.now_ns();
        if now >= next_ping_ns {
            let ping = Ping {
                origin_ns: now,
                ..Default::default()
            };
            pings.publish(now, ping)?;
            // After a stall, pick up the rhythm from now rather than bursting to catch up.
            next_ping_ns = (next_ping_ns + period_ns).max(now + 1);
        }
        node.drain(&mut pongs, |pong| {
            let rtt = now.saturating_sub(pong.origin_ns);
            trips.count += 1;
            trips.last_ns = rtt;
            trips.max_ns = trips.max_ns.max(rtt);
            last_answer_ns = now;
        })?;
        let answered = now.saturating_sub(last_answer_ns) <= timeout_ns;
        match answered {
            true => node.set_state(ServiceState::Running)?,
            false => node.degrade(&"no pong within the timeout")?,
        }
        node.keep_alive()?;
        let until_ping = Duration::from_nanos(next_ping_ns.saturating_sub(node.now_ns()));
        node.wait(&[pongs.waker()], until_ping)?;
    }
    tracing::info!(
        round_trips = trips.count,
        max_ms = trips.max_ns as f64 / 1e6,
        "ticker done"
    );
    Ok(trips)
}
