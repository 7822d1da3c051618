//! The real autopilot bridge in front of the real simulator over MAVLink on TCP, with the test
//! on the iceoryx2 bus in the pipeline's place: the states it publishes against the simulator's
//! truth, gimbal rates and the release carried out, and a lost link seen as degraded.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, GimbalRateCommand, Heartbeat, Name, PayloadPhase, ReleaseCommand, ServiceState,
    SimTruth,
};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

fn write(dir: &Path, name: &str, text: String) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn latest<M: trackdrop_messages::Message>(
    subscriber: &mut <IpcBus as Transport>::Subscriber<M>,
    timeout: Duration,
    accept: impl Fn(&M) -> bool,
) -> Option<M> {
    wait_for(timeout, || {
        let mut last = None;
        while let Some(m) = subscriber.try_recv().unwrap() {
            last = Some(m);
        }
        last.filter(|m| accept(m))
    })
}

fn bridge_state(
    heartbeats: &mut <IpcBus as Transport>::Subscriber<Heartbeat>,
    wanted: ServiceState,
) -> bool {
    wait_for(Duration::from_secs(8), || {
        let mut seen = None;
        while let Some(h) = heartbeats.try_recv().unwrap() {
            if h.header.source.as_str() == "autopilot" {
                seen = Some(h.state);
            }
        }
        seen.filter(|s| *s == wanted)
    })
    .is_some()
}

#[test]
fn the_bridge_carries_state_rates_and_release_between_mavlink_and_the_bus() {
    let _serial = serial();
    let vehicle = unique_vehicle("bridge");
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let scenario = format!(
        "{}/deploy/scenarios/drop-20m.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let sim_config = write(
        dir.path(),
        "sim.toml",
        format!("scenario = \"{scenario}\"\ntcp_listen = \"127.0.0.1:{port}\"\nudp_send = \"\"\n"),
    );
    let bridge_config = write(
        dir.path(),
        "autopilot.toml",
        format!(
            "connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.2\nlink_timeout_s = 1.5\n"
        ),
    );
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut uav = bus.subscriber(topics::UAV_STATE).unwrap();
    let mut gimbal = bus.subscriber(topics::GIMBAL_STATE).unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let name = Name::new("test").unwrap();
    let mut rates = Outbox::new(
        bus.publisher(topics::GIMBAL_RATE_COMMAND).unwrap(),
        name,
        SharedCounters::default(),
    );
    let mut release = Outbox::new(
        bus.publisher(topics::RELEASE_COMMAND).unwrap(),
        name,
        SharedCounters::default(),
    );

    // The bridge first, with nobody to talk to: it waits, degraded, and connects later.
    let _bridge = Running::spawn(
        Command::new(bin("trackdrop-autopilot"))
            .args(["--vehicle", &vehicle, "--config"])
            .arg(&bridge_config),
    );
    assert!(
        bridge_state(&mut heartbeats, ServiceState::Degraded),
        "degraded without an autopilot"
    );
    let mut sim = Running::spawn(
        Command::new(bin("trackdrop-sim"))
            .args(["--vehicle", &vehicle, "--config"])
            .arg(&sim_config),
    );
    assert!(
        bridge_state(&mut heartbeats, ServiceState::Running),
        "running once the autopilot talks"
    );

    // State at the requested 50 Hz, on the bus clock, close to the truth at its stamp.
    let first = latest(&mut uav, Duration::from_secs(5), |_| true).expect("UAV state");
    let start = Instant::now();
    let mut count = 0;
    let mut worst = (0.0f64, 0.0f64);
    let mut truths: Vec<SimTruth> = Vec::new();
    while start.elapsed() < Duration::from_secs(2) {
        while let Some(t) = truth.try_recv().unwrap() {
            truths.push(t);
        }
        while let Some(s) = uav.try_recv().unwrap() {
            count += 1;
            if let Some(t) = truths
                .iter()
                .min_by_key(|t| t.header.stamp_ns.abs_diff(s.header.stamp_ns))
            {
                let dp = (0..3)
                    .map(|i| (s.position_ned_m[i] - t.uav_position_ned_m[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                let dq = s
                    .ned_from_body_wxyz
                    .iter()
                    .zip(t.uav_ned_from_body_wxyz)
                    .map(|(a, b)| a * b)
                    .sum::<f64>()
                    .abs();
                worst = (worst.0.max(dp), worst.1.max(2.0 * dq.min(1.0).acos()));
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(first.header.stamp_ns <= MonotonicClock.now_ns());
    assert!((80..=120).contains(&count), "{count} states in 2 s");
    // GPS bias (0.3 m) and baro bias (0.5 m) sigmas, and 20 ms truth spacing at 6 m/s.
    assert!(worst.0 < 2.5, "position off the truth by {} m", worst.0);
    assert!(worst.1 < 0.05, "attitude off the truth by {} rad", worst.1);

    // Gimbal rates: tilt up at 0.2 rad/s for a second, then hold.
    let before = latest(&mut truth, Duration::from_secs(1), |_| true)
        .unwrap()
        .gimbal_tilt_rad;
    let command = |tilt: f64| GimbalRateCommand {
        tilt_rate_rad_s: tilt,
        ..Default::default()
    };
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1000) {
        rates
            .publish(MonotonicClock.now_ns(), command(0.2))
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    rates
        .publish(MonotonicClock.now_ns(), command(0.0))
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let after = latest(&mut truth, Duration::from_secs(1), |_| true)
        .unwrap()
        .gimbal_tilt_rad;
    assert!(
        ((after - before) - 0.2).abs() < 0.06,
        "tilted by {} rad",
        after - before
    );
    let reported = latest(&mut gimbal, Duration::from_secs(1), |_| true).unwrap();
    assert!(
        (reported.tilt_rad - after).abs() < 0.02,
        "the bridge reports {} vs {after}",
        reported.tilt_rad
    );

    // The release reaches the gripper.
    release
        .publish(
            MonotonicClock.now_ns(),
            ReleaseCommand {
                track_id: 1,
                ..Default::default()
            },
        )
        .unwrap();
    latest(&mut truth, Duration::from_secs(3), |t| {
        t.payload != PayloadPhase::Carried
    })
    .expect("the payload left the hook");

    // The autopilot goes away: the bridge says so, and the state stops.
    sim.signal(libc::SIGKILL);
    sim.wait_exit(Duration::from_secs(5)).unwrap();
    assert!(
        bridge_state(&mut heartbeats, ServiceState::Degraded),
        "degraded after the link is lost"
    );
    std::thread::sleep(Duration::from_millis(200));
    while uav.try_recv().unwrap().is_some() {}
    std::thread::sleep(Duration::from_millis(500));
    assert!(uav.try_recv().unwrap().is_none(), "no state without a link");
}
