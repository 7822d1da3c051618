//! The gimbal service, a loop around `trackdrop_pointing::Pointing`: the joint rates that keep
//! the camera on the primary track (paper 4), or a search sweep without one, on
//! `gimbal/rate_command`: at once when the track has a new observation (so a frame's latency is
//! one pass through the pipeline, not a wait for a tick), and at `rate_hz` in between.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, GimbalMode, GimbalRateCommand, ServiceState, Tracks};
use trackdrop_runtime::{require_rate, Invalid, RunError, ServiceConfig, ServiceNode};

use trackdrop_messages::BENCH_GIMBAL;
use trackdrop_pointing::{Pointing, PointingConfig};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GimbalConfig {
    /// The paper controls at 20 Hz (0.05 s steps).
    pub rate_hz: f64,
    #[serde(flatten)]
    pub pointing: PointingConfig,
}

impl Default for GimbalConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            pointing: PointingConfig::default(),
        }
    }
}

impl ServiceConfig for GimbalConfig {
    fn validate(&self) -> Result<(), Invalid> {
        require_rate("rate_hz", self.rate_hz, 500.0)?;
        self.pointing.validate()
    }
}

pub fn run<T: Transport>(node: &mut ServiceNode<T>, config: &GimbalConfig) -> Result<(), RunError> {
    let mut pointing = Pointing::new(config.pointing);
    let mut tracks_in = node.subscriber(topics::TRACKS)?;
    let mut uav_in = node.subscriber(topics::UAV_STATE)?;
    let mut gimbal_in = node.subscriber(topics::GIMBAL_STATE)?;
    let mut commands = node.outbox(topics::GIMBAL_RATE_COMMAND)?;
    let mut takeovers = node.subscriber(topics::BENCH_TAKEOVER)?;
    let mut bench_until_ns = 0;
    let (mut tracks, mut uav, mut gimbal) = (None, None, None);
    let period_ns = (1e9 / config.rate_hz) as u64;
    let mut next_ns = node.now_ns();
    node.set_state(ServiceState::Running)?;
    let mut followed_update_ns = 0;
    while !node.should_stop() {
        node.drain(&mut tracks_in, |t| tracks = Some(t))?;
        node.drain(&mut uav_in, |u| uav = Some(u))?;
        node.drain(&mut gimbal_in, |g| gimbal = Some(g))?;
        node.drain(&mut takeovers, |t| {
            if t.what.as_str() == BENCH_GIMBAL {
                bench_until_ns = t.until_ns;
            }
        })?;
        let update_ns = tracks.as_ref().map_or(0, primary_update_ns);
        let now = node.now_ns();
        // `trackdrop actuate gimbal` drives it: two commanders would fight over the mount.
        let yielded = now < bench_until_ns;
        if yielded {
            node.degrade(&"yielding the gimbal to trackdrop actuate")?;
            next_ns = now + period_ns;
        } else {
            node.set_state(ServiceState::Running)?;
        }
        if !yielded && (now >= next_ns || update_ns > followed_update_ns) {
            let (mode, rates) =
                pointing.command(now, tracks.as_ref(), uav.as_ref(), gimbal.as_ref());
            let track_update_ns = if mode == GimbalMode::Track {
                update_ns
            } else {
                0
            };
            commands.publish(
                now,
                GimbalRateCommand {
                    mode,
                    yaw_rate_rad_s: rates.yaw_rad_s,
                    tilt_rate_rad_s: rates.tilt_rad_s,
                    track_update_ns,
                    ..Default::default()
                },
            )?;
            followed_update_ns = update_ns;
            next_ns = now + period_ns;
        }
        node.keep_alive()?;
        let until = Duration::from_nanos(next_ns.saturating_sub(node.now_ns()));
        // Wake for the tick; inputs are drained then (the latest of each is what counts).
        node.wait(&[tracks_in.waker(), takeovers.waker()], until)?;
    }
    Ok(())
}

fn primary_update_ns(tracks: &Tracks) -> u64 {
    tracks.primary().map_or(0, |t| t.last_update_ns)
}
