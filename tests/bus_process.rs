//! Real processes on the real iceoryx2 bus.

use std::process::Command;
use std::time::Duration;

use crate::common::*;
use trackdrop_bus::ipc::{dead_node_pids, IpcBus};
use trackdrop_bus::{recv_timeout, Transport};
use trackdrop_messages::{topics, Heartbeat, Name, Ping, ServiceState};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

/// Pings the echo process until an answer to one of these pings comes back (on a loaded
/// machine the answer to one may arrive after the next is sent).
fn answered_within(
    bus: &IpcBus,
    pings: &mut Outbox<<IpcBus as Transport>::Publisher<Ping>, Ping>,
    pongs: &mut <IpcBus as Transport>::Subscriber<Ping>,
    timeout: Duration,
) -> bool {
    let first_ns = MonotonicClock.now_ns();
    wait_for(timeout, || {
        let now = MonotonicClock.now_ns();
        pings
            .publish(
                now,
                Ping {
                    origin_ns: now,
                    ..Default::default()
                },
            )
            .unwrap();
        recv_timeout(bus, pongs, Duration::from_millis(20))
            .unwrap()
            .filter(|pong| pong.origin_ns >= first_ns)
    })
    .is_some()
}

#[test]
fn a_restarted_process_reconnects_after_sigkill_and_its_dead_node_is_cleaned_up() {
    let _serial = serial();
    let vehicle = unique_vehicle("restart");
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut pongs = bus.subscriber(topics::PONG).unwrap();
    let mut pings = Outbox::new(
        bus.publisher(topics::PING).unwrap(),
        Name::new("test").unwrap(),
        SharedCounters::default(),
    );
    let echo = || {
        Running::spawn(Command::new(bin("trackdrop-echo")).args([
            "--vehicle",
            &vehicle,
            "--name",
            "echo",
        ]))
    };

    let mut first = echo();
    assert!(
        answered_within(&bus, &mut pings, &mut pongs, Duration::from_secs(10)),
        "the echo never answered"
    );

    let dead_pid = first.pid();
    first.signal(libc::SIGKILL);
    first
        .wait_exit(Duration::from_secs(5))
        .expect("SIGKILL ends the process");
    assert!(
        dead_node_pids().unwrap().contains(&dead_pid),
        "a SIGKILLed process leaves its iceoryx2 node behind, or this test proves nothing"
    );

    let _second = echo();
    assert!(
        answered_within(&bus, &mut pings, &mut pongs, Duration::from_secs(10)),
        "no answer from the restarted echo on the same topics"
    );
    assert!(
        !dead_node_pids().unwrap().contains(&dead_pid),
        "the restart did not clean up the dead node"
    );
}

#[test]
fn the_ticker_and_echo_processes_exchange_pings_and_the_ticker_notices_a_dead_echo() {
    let _serial = serial();
    let vehicle = unique_vehicle("pair");
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let spawn = |binary: &str, name: &str| {
        Running::spawn(Command::new(bin(binary)).args(["--vehicle", &vehicle, "--name", name]))
    };
    let ticker_state = |heartbeats: &mut <IpcBus as Transport>::Subscriber<_>, wanted, timeout| {
        wait_for(timeout, || {
            let beat: Heartbeat =
                recv_timeout(&bus, heartbeats, Duration::from_millis(50)).unwrap()?;
            (beat.header.source.as_str() == "ticker" && beat.state == wanted).then_some(beat)
        })
    };
    let echo = spawn("trackdrop-echo", "echo");
    let mut ticker = spawn("trackdrop-ticker", "ticker");
    let running = ticker_state(
        &mut heartbeats,
        ServiceState::Running,
        Duration::from_secs(10),
    )
    .expect("ticker never ran");
    let answered = wait_for(GIVE_UP, || {
        let beat: Heartbeat =
            recv_timeout(&bus, &mut heartbeats, Duration::from_millis(50)).unwrap()?;
        (beat.header.source.as_str() == "echo" && beat.counters.published > 3).then_some(beat)
    });
    assert!(answered.is_some(), "the echo answered no pings");
    drop(echo);
    if ticker_state(
        &mut heartbeats,
        ServiceState::Degraded,
        Duration::from_secs(5),
    )
    .is_none()
    {
        panic!(
            "the ticker did not notice the echo was gone (ticker exit status: {:?})",
            ticker.child.try_wait()
        );
    }
    let _echo = spawn("trackdrop-echo", "echo");
    let back = ticker_state(
        &mut heartbeats,
        ServiceState::Running,
        Duration::from_secs(5),
    )
    .expect("the ticker did not recover");
    assert!(back.counters.received > running.counters.received);
}
