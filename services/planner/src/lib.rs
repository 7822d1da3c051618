//! The planner service: a loop around `trackdrop_planning`'s decision (approach guidance, the
//! release decision and the safety envelope) and the operator's authorization. At `rate_hz` it publishes
//! the plan with the reason for any refusal on `planner/release_plan`, the approach on
//! `planner/guidance`, and, once, `planner/release_command`.

use std::time::Duration;

use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, PlannerState, ServiceState};
use trackdrop_runtime::{unix_ms, ConfigError, RunError, ServiceNode};

use trackdrop_authorization::Authorizer;
use trackdrop_planning::bench;
use trackdrop_planning::decision::{Inputs, Planner};
pub use trackdrop_planning::service_config::PlannerServiceConfig;

/// The vehicle's status comes once a second: older than this, the bridge or the link is down.
const BENCH_STATUS_MAX_AGE_NS: u64 = 3_000_000_000;

pub fn run<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &PlannerServiceConfig,
) -> Result<(), RunError> {
    let mut authorizer =
        Authorizer::new(node.vehicle(), &config.operators).map_err(ConfigError::unusable)?;
    if config.operators.is_empty() {
        tracing::warn!("no operator keys configured: this planner will never release");
    }
    let mut planner = Planner::new(config.planner.clone());
    let mut tracks_in = node.subscriber(topics::TRACKS)?;
    let mut uav_in = node.subscriber(topics::UAV_STATE)?;
    let mut health_in = node.subscriber(topics::HEALTH)?;
    let mut vehicle_in = node.subscriber(topics::VEHICLE_STATUS)?;
    let mut operator_in = node.subscriber(topics::OPERATOR_COMMAND)?;
    let mut bench_in = node.subscriber(topics::BENCH_RELEASE)?;
    let mut plans = node.outbox(topics::RELEASE_PLAN)?;
    let mut guidance = node.outbox(topics::GUIDANCE_SETPOINT)?;
    let mut releases = node.outbox(topics::RELEASE_COMMAND)?;
    let (mut tracks, mut uav, mut health, mut vehicle) = (None, None, None, None);
    let period_ns = (1e9 / config.rate_hz) as u64;
    let mut next_ns = node.now_ns();
    let mut last_state = PlannerState::Idle;
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        let counters = node.counters().clone();
        node.drain(&mut operator_in, |command| match authorizer.apply(&command, unix_ms()) {
            Ok(()) => tracing::warn!(action = ?command.action, track = command.target_track_id, "operator command accepted"),
            Err(e) => {
                tracing::warn!(error = %e, "operator command refused");
                counters.count_rejection(&format!("operator command refused: {e}"));
            }
        })?;
        node.drain(&mut tracks_in, |t| tracks = Some(t))?;
        node.drain(&mut uav_in, |u| uav = Some(u))?;
        node.drain(&mut health_in, |h| health = Some(h))?;
        node.drain(&mut vehicle_in, |v| vehicle = Some(v))?;
        let mut bench = None;
        node.drain(&mut bench_in, |command| bench = Some(command))?;
        // After the drain: a release is never stamped before the request it answers.
        let now = node.now_ns();
        if let Some(command) = bench {
            let checked = authorizer
                .bench_release(&command, unix_ms())
                .map_err(|e| e.to_string())
                .and_then(|()| {
                    bench::bench_release(vehicle.as_ref(), now, BENCH_STATUS_MAX_AGE_NS)
                        .map_err(|e| e.to_string())
                });
            match checked {
                Ok(release) => {
                    tracing::warn!("bench release: signed, and the vehicle is disarmed");
                    releases.publish(now, release)?;
                }
                Err(why) => {
                    tracing::warn!("bench release refused: {why}");
                    counters.count_rejection(&format!("bench release refused: {why}"));
                }
            }
        }
        if now >= next_ns {
            let track = tracks
                .as_ref()
                .and_then(|t: &trackdrop_messages::Tracks| t.primary().copied());
            let decision = planner.step(
                &Inputs {
                    now_ns: now,
                    now_unix_ms: unix_ms(),
                    track: track.as_ref(),
                    uav: uav.as_ref(),
                    health: health.as_ref(),
                    vehicle: vehicle.as_ref(),
                },
                &authorizer,
            );
            if decision.plan.state != last_state {
                tracing::info!(state = ?decision.plan.state, refusal = ?decision.plan.refusal, "planner");
                last_state = decision.plan.state;
            }
            if let Some(release) = decision.release {
                tracing::warn!(
                    track = release.track_id,
                    predicted_miss_m = release.predicted_miss_m,
                    "release"
                );
                releases.publish(now, release)?;
            }
            if let Some(g) = decision.guidance {
                guidance.publish(now, g)?;
            }
            plans.publish(now, decision.plan)?;
            next_ns = (next_ns + period_ns).max(now + 1);
        }
        node.keep_alive()?;
        let until = Duration::from_nanos(next_ns.saturating_sub(node.now_ns()));
        node.wait(&[operator_in.waker(), bench_in.waker()], until)?;
    }
    Ok(())
}
