use std::sync::Arc;
use std::time::Duration;

use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::zenoh::ZenohBus;
use trackdrop_messages::ServiceState;
use trackdrop_runtime::{RunError, ServiceNode};

use trackdrop_supervision::flight::Flight;

use crate::{pump, Direction, GatewayConfig, SCHEMA_KEY};

/// Runs both directions: the downlink on this thread (with the node's heartbeat), the uplink
/// on a second thread with its own iceoryx2 node, as iceoryx2 ports stay on their thread.
pub fn run(node: &mut ServiceNode<IpcBus>, config: &GatewayConfig) -> Result<(), RunError> {
    let session = config.zenoh.open()?;
    let zenoh = Arc::new(ZenohBus::new(session, node.vehicle()));
    let to_ground: Vec<String> = config
        .topics(Direction::ToGround)
        .iter()
        .map(|t| t.to_string())
        .collect();
    let from_ground: Vec<String> = config
        .topics(Direction::FromGround)
        .iter()
        .map(|t| t.to_string())
        .collect();
    tracing::info!(?to_ground, ?from_ground, zenoh = ?config.zenoh, "gateway routes");
    // What a client needs to decode the topics without our code, for as long as we route.
    let schema = trackdrop_schema::rendered().map_err(|e| RunError::Failed(e.to_string()))?;
    let _schema = zenoh.serve(SCHEMA_KEY, schema.json.clone(), "application/json")?;
    // What the ground's live view needs of the configs this vehicle flies.
    let setup = serde_json::to_string(&Flight::read().setup)
        .map_err(|e| RunError::Failed(format!("cannot encode the vehicle's setup: {e}")))?;
    let _setup = zenoh.serve(trackdrop_view::SETUP_KEY, setup, "application/json")?;

    let uplink = {
        let zenoh = zenoh.clone();
        let counters = node.counters().clone();
        let stop = node.stop_flag().clone();
        let vehicle = node.vehicle().to_owned();
        let name = format!("{}-uplink", node.name());
        std::thread::Builder::new()
            .name("uplink".into())
            .spawn(move || -> Result<(), RunError> {
                let topics: Vec<&str> = from_ground.iter().map(String::as_str).collect();
                let result = IpcBus::open(&vehicle, &name)
                    .map_err(RunError::from)
                    .and_then(|bus| {
                        pump(&*zenoh, &bus, &topics, &counters, &stop, || {
                            Ok(Duration::MAX)
                        })
                    });
                // A gateway that can no longer carry the operator's commands must not go on
                // beating as healthy: stop the downlink too, so the supervisor restarts us.
                if result.is_err() {
                    stop.request();
                }
                result
            })
            .map_err(|e| RunError::Failed(format!("cannot start the uplink thread: {e}")))?
    };

    let thumbnails = config.thumbnails.map(|thumbnails| {
        let zenoh = zenoh.clone();
        let counters = node.counters().clone();
        let stop = node.stop_flag().clone();
        let vehicle = node.vehicle().to_owned();
        let name = format!("{}-thumbnails", node.name());
        std::thread::spawn(move || {
            let result =
                crate::thumbnail::run(zenoh, &vehicle, &name, thumbnails, counters, stop.clone());
            if let Err(e) = &result {
                tracing::error!(error = %e, "thumbnails stopped");
            }
            result
        })
    });

    node.set_state(ServiceState::Running)?;
    let topics: Vec<&str> = to_ground.iter().map(String::as_str).collect();
    let downlink = pump(
        node.bus(),
        &*zenoh,
        &topics,
        node.counters(),
        node.stop_flag(),
        || {
            node.keep_alive()?;
            Ok(node.until_next_beat())
        },
    );
    node.stop_flag().request();
    let uplink = uplink
        .join()
        .map_err(|_| RunError::Failed("the uplink thread panicked".into()))?;
    // Thumbnails are a convenience: their failure is logged, never the gateway's.
    if let Some(thread) = thumbnails {
        let _ = thread.join();
    }
    downlink.and(uplink)
}
