//! The fusion service: every observation through the configured filter and Algorithm 1's
//! tracker; the tracks, with the primary target, on `fusion/tracks` after every fused
//! observation and at least at `publish_rate_hz` (so consumers see a track coast and expire).

use std::time::Duration;

use trackdrop_bus::{Subscriber, Transport};
use trackdrop_fusion::messages::{observation, tracks_message};
use trackdrop_fusion::tracker::{Outcome, Rejection, Tracker};

use trackdrop_messages::{topics, ServiceState};
use trackdrop_runtime::{ConfigError, RunError, ServiceNode};

pub use trackdrop_fusion::FusionConfig;

pub fn run<T: Transport>(node: &mut ServiceNode<T>, config: &FusionConfig) -> Result<(), RunError> {
    let spec = config
        .spec(trackdrop_runtime::read_text)
        .map_err(ConfigError::unusable)?;
    tracing::info!(filter = spec.name(), "fusing");
    let mut tracker = Tracker::new(config.tracker, spec);
    let mut observations = node.subscriber(topics::OBSERVATIONS)?;
    let mut tracks = node.outbox(topics::TRACKS)?;
    let period_ns = (1e9 / config.publish_rate_hz) as u64;
    let mut next_publish_ns = node.now_ns();
    let mut taken = 0u64;
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        let counters = node.counters().clone();
        let mut fused = false;
        node.drain(&mut observations, |o| {
            taken += 1;
            match tracker.observe(&observation(&o)) {
                Outcome::Fused { .. } | Outcome::Started { .. } | Outcome::Restarted { .. } => {
                    fused = true
                }
                Outcome::Rejected(Rejection::Stale) => counters.stale(),
                Outcome::Rejected(why) => counters.reject(&format!("{why:?}")),
            }
        })?;
        let now = node.now_ns();
        if fused || now >= next_publish_ns {
            tracker.maintain(now);
            tracks.publish(now, tracks_message(&tracker, now, taken))?;
            next_publish_ns = now + period_ns;
        }
        node.keep_alive()?;
        let until = Duration::from_nanos(next_publish_ns.saturating_sub(node.now_ns()));
        node.wait(&[observations.waker()], until)?;
    }
    Ok(())
}
