//! The geolocator service, a loop around `trackdrop_geolocation::Locator`: detections, UAV
//! state and gimbal state in; for each detection, the pose at the frame's capture time and the
//! point on the ground, with the error model's features, out on `geolocator/observations`.

use std::time::Duration;

use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, ServiceState};
use trackdrop_runtime::{ConfigError, RunError, ServiceNode};

use trackdrop_geolocation::{LocateError, Locator};

/// The service's config is the locator's: nothing of its own beside it.
pub use trackdrop_geolocation::LocateConfig as GeolocatorConfig;

pub fn run<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &GeolocatorConfig,
) -> Result<(), RunError> {
    let mut locator =
        Locator::new(config, trackdrop_runtime::read_text).map_err(ConfigError::unusable)?;
    let mut detections = node.subscriber(topics::DETECTIONS)?;
    let mut uav = node.subscriber(topics::UAV_STATE)?;
    let mut gimbal = node.subscriber(topics::GIMBAL_STATE)?;
    let mut observations = node.outbox(topics::OBSERVATIONS)?;
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        let counters = node.counters().clone();
        let now = node.now_ns();
        node.drain(&mut uav, |s| {
            if let Err(e) = locator.add_uav(&s, now) {
                counters.reject(&e);
            }
        })?;
        node.drain(&mut gimbal, |g| {
            if let Err(e) = locator.add_gimbal(&g, now) {
                counters.reject(&e);
            }
        })?;
        node.drain(&mut detections, |d| locator.add_detections(d, now))?;
        for result in locator.ready(now) {
            match result {
                Ok(found) => {
                    for o in found {
                        observations.publish(o.header.stamp_ns, o)?;
                    }
                }
                Err(LocateError::Stale) => counters.stale(),
                Err(e) => counters.reject(&e),
            }
        }
        node.keep_alive()?;
        node.wait(
            &[detections.waker(), uav.waker(), gimbal.waker()],
            Duration::from_millis(20),
        )?;
    }
    Ok(())
}
