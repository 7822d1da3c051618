//! The gateway between iceoryx2 and Zenoh, against a Zenoh peer from PyPI (eclipse-zenoh) that
//! decodes and encodes the wire format on its own (tests/peers/zenoh_peer.py).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{recv_timeout, Subscriber, Transport};
use trackdrop_messages::{topics, Heartbeat, Name, Ping, ServiceState};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

struct Gateway {
    _dir: tempfile::TempDir,
    vehicle: String,
    endpoint: String,
    process: Running,
}

fn start_gateway(test: &str) -> Gateway {
    let vehicle = unique_vehicle(test);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("gateway.toml");
    std::fs::write(
        &config,
        format!(
            r#"
[zenoh]
mode = "peer"
listen = ["{endpoint}"]
connect = []
multicast_scouting = false

[[routes]]
topic = "diagnostics/pong"
direction = "to_ground"

[[routes]]
topic = "diagnostics/ping"
direction = "from_ground"
"#
        ),
    )
    .unwrap();
    let bus = IpcBus::open(&vehicle, "test-watch").unwrap();
    let mut beats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let process = Running::spawn(
        Command::new(bin("trackdrop-gateway"))
            .args(["--vehicle", &vehicle, "--name", "gateway", "--config"])
            .arg(&config),
    );
    // The Zenoh peers connect as clients, which fails at once if nothing listens yet: wait for
    // the gateway to report itself running, which it does once its session is open.
    wait_for(GIVE_UP, || {
        let beat: Heartbeat = recv_timeout(&bus, &mut beats, Duration::from_millis(50)).unwrap()?;
        (beat.header.source.as_str() == "gateway" && beat.state == ServiceState::Running)
            .then_some(())
    })
    .expect("the gateway never ran");
    Gateway {
        _dir: dir,
        vehicle,
        endpoint,
        process,
    }
}

#[test]
fn the_gateway_delivers_bus_messages_to_a_zenoh_subscriber_in_another_process() {
    let _serial = serial();
    let gateway = start_gateway("down");
    let key = format!("trackdrop/{}/diagnostics/pong", gateway.vehicle);
    let mut listener = Running::spawn(
        Command::new(python())
            .arg(peer_script("zenoh_peer.py"))
            .args(["listen", &gateway.endpoint, &key, "1", "20"])
            .stdout(Stdio::piped()),
    );
    let mut lines = BufReader::new(listener.child.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");

    let bus = IpcBus::open(&gateway.vehicle, "test").unwrap();
    let mut pongs = Outbox::new(
        bus.publisher(topics::PONG).unwrap(),
        Name::new("test").unwrap(),
        SharedCounters::default(),
    );
    // Zenoh drops what is sent before a subscription has reached the sender: send until heard.
    let heard = std::thread::scope(|scope| {
        let handle = scope.spawn(|| lines.next().map(|l| l.unwrap()));
        for origin_seq in 0..400u64 {
            if handle.is_finished() {
                break;
            }
            let now = MonotonicClock.now_ns();
            pongs
                .publish(
                    now,
                    Ping {
                        origin_ns: 42,
                        origin_seq,
                        ..Default::default()
                    },
                )
                .unwrap();
            std::thread::sleep(Duration::from_millis(50));
        }
        handle.join().unwrap()
    });
    let line = heard.expect("the Zenoh peer heard nothing");
    let heard: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(heard["source"], "test");
    assert_eq!(heard["origin_ns"], 42);
    assert_eq!(
        heard["seq"], heard["origin_seq"],
        "the header was not forwarded unchanged: {heard}"
    );
    assert!(listener
        .wait_exit(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    drop(gateway);
}

#[test]
fn malformed_bytes_from_zenoh_are_counted_and_dropped_and_valid_ones_reach_the_bus() {
    let _serial = serial();
    let gateway = start_gateway("up");
    let bus = IpcBus::open(&gateway.vehicle, "test").unwrap();
    let mut pings = bus.subscriber(topics::PING).unwrap();
    let mut beats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let key = format!("trackdrop/{}/diagnostics/ping", gateway.vehicle);
    let mut ground = Running::spawn(
        Command::new(python())
            .arg(peer_script("zenoh_peer.py"))
            .args(["put", &gateway.endpoint, &key, "3", "5"]),
    );

    let ping: Ping = wait_for(GIVE_UP, || {
        recv_timeout(&bus, &mut pings, Duration::from_millis(50)).unwrap()
    })
    .expect("no valid ping crossed the gateway");
    assert_eq!(
        (
            ping.header.stamp_ns,
            ping.header.seq,
            ping.header.source.as_str(),
            ping.origin_ns,
            ping.origin_seq
        ),
        (1_005, 5, "ground", 7_005, 9_005),
        "the Python encoder and the Rust decoder disagree"
    );
    assert!(ground
        .wait_exit(Duration::from_secs(20))
        .is_some_and(|s| s.success()));
    let beat: Heartbeat = wait_for(GIVE_UP, || {
        let beat: Heartbeat = recv_timeout(&bus, &mut beats, Duration::from_millis(50)).unwrap()?;
        (beat.header.source.as_str() == "gateway" && beat.counters.rejected > 0).then_some(beat)
    })
    .expect("the gateway did not count the malformed payloads");
    // Each round sends its four malformed payloads before the valid one.
    assert!(beat.counters.rejected >= 4, "{:?}", beat.counters);
    assert!(
        alive(gateway.process.pid()),
        "malformed input brought the gateway down"
    );
    while let Some(ping) = pings.try_recv().unwrap() {
        assert_eq!(
            ping.origin_ns, 7_005,
            "something other than the valid ping was forwarded"
        );
    }
}
