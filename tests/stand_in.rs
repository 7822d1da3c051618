//! Service logic without processes: the ticker and the echo run their real `run` functions on
//! the in-process bus, as any service's test can.

use std::sync::Arc;
use std::time::Duration;

use crate::common::wait_for;
use trackdrop_bus::in_process::InProcessBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, Heartbeat, ServiceState};
use trackdrop_runtime::{MonotonicClock, ServiceNode, StopFlag};

#[test]
fn ticker_and_echo_exchange_pings_on_the_in_process_bus_and_stop_on_request() {
    let bus = InProcessBus::new();
    let stop = StopFlag::new();
    let watcher = bus.node("uav9");
    let mut beats = watcher.subscriber(topics::HEARTBEAT).unwrap();
    let mut pongs = watcher.subscriber(topics::PONG).unwrap();
    let node = |name: &str| {
        ServiceNode::new(
            bus.node("uav9"),
            Arc::new(MonotonicClock),
            "uav9",
            name,
            stop.clone(),
        )
        .unwrap()
    };
    let (mut echo_node, mut ticker_node) = (node("echo"), node("ticker"));
    let (trips, echo) = std::thread::scope(|scope| {
        let echo = scope.spawn(|| trackdrop_echo::run(&mut echo_node, &Default::default()));
        let config = trackdrop_ticker::TickerConfig {
            rate_hz: 100.0,
            ..Default::default()
        };
        let ticker = scope.spawn(move || trackdrop_ticker::run(&mut ticker_node, &config));
        // 25 answers seen here: the ticker has measured at least 20 of them by then.
        let mut answers = 0;
        wait_for(Duration::from_secs(30), || {
            answers += std::iter::from_fn(|| pongs.try_recv().unwrap()).count();
            (answers >= 25).then_some(())
        });
        stop.request();
        (ticker.join().unwrap(), echo.join().unwrap())
    });
    echo.unwrap();
    let trips = trips.unwrap();
    assert!(
        trips.count >= 20,
        "only {} round trips measured",
        trips.count
    );
    // Round-trip times are the bus benchmark's; a loaded machine still answers within a second.
    assert!(
        trips.max_ns < 1_000_000_000,
        "a round trip took {} ms",
        trips.max_ns / 1_000_000
    );

    let beats: Vec<Heartbeat> = std::iter::from_fn(|| beats.try_recv().unwrap()).collect();
    for service in ["ticker", "echo"] {
        assert!(
            beats
                .iter()
                .any(|b| b.header.source.as_str() == service && b.state == ServiceState::Running),
            "no running heartbeat from {service}"
        );
    }
}
