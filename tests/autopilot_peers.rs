//! The bridge against pymavlink autopilots written from ArduPilot's and PX4's sources: a
//! safety pilot taking over, streams refused, silent and flooded, and PX4's gimbal manager,
//! OFFBOARD and gripper.

use std::process::Command;
use std::time::{Duration, Instant};

use super::autopilot_bridge::{bridge_state, latest, write};
use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, AutopilotKind, GimbalMode, GimbalRateCommand, GuidanceSetpoint, Heartbeat, Name,
    PayloadState, ReleaseCommand, ReleaseEvidence, ServiceState,
};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

/// A pymavlink ArduCopter, then an ArduPlane (tests/peers/pilot_takes_over.py), in LOITER: the
/// bridge asks for that vehicle's GUIDED (4, then 15), flies the planner's setpoints with the
/// heading held, and once the safety pilot switches back to LOITER sends no setpoint and asks
/// for no mode, and says so on `autopilot/vehicle_status`.
#[test]
fn the_bridge_asks_for_its_vehicles_guided_mode_holds_the_heading_and_yields_to_the_pilot() {
    let _serial = serial();
    for (kind, guided, autopilot) in [
        ("copter", 4.0, AutopilotKind::ArduCopter),
        ("plane", 15.0, AutopilotKind::ArduPlane),
    ] {
        let vehicle = unique_vehicle("pilot");
        let dir = tempfile::tempdir().unwrap();
        let port = free_port();
        let script = Command::new(python())
            .arg(peer_script("pilot_takes_over.py"))
            .args([port.to_string(), kind.to_owned()])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut script = Running { child: script };
        let config = write(
            dir.path(),
            "autopilot.toml",
            format!("connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.2\ncommand_timeout_s = 0.2\n"),
        );
        let bus = IpcBus::open(&vehicle, "test").unwrap();
        let mut statuses = bus.subscriber(topics::VEHICLE_STATUS).unwrap();
        let mut guidance = Outbox::new(
            bus.publisher(topics::GUIDANCE_SETPOINT).unwrap(),
            Name::new("planner").unwrap(),
            SharedCounters::default(),
        );
        let _bridge = service("trackdrop-autopilot", &vehicle, Some(&config));
        let north = GuidanceSetpoint {
            velocity_ned_m_s: [3.0, 0.0, 0.0],
            yaw_rad: f64::NAN,
            ..Default::default()
        };
        // The planner keeps guiding, as it would until it sees the override.
        let mut overridden = None;
        let exited = wait_for(Duration::from_secs(40), || {
            guidance.publish(MonotonicClock.now_ns(), north).unwrap();
            while let Some(s) = statuses.try_recv().unwrap() {
                if s.pilot_override_ns > 0 {
                    overridden = Some(s);
                }
            }
            std::thread::sleep(Duration::from_millis(50));
            script.child.try_wait().unwrap()
        });
        assert!(exited.is_some_and(|s| s.success()), "{kind}: {exited:?}");
        let mut out = String::new();
        std::io::Read::read_to_string(script.child.stdout.as_mut().unwrap(), &mut out).unwrap();
        let summary: serde_json::Value =
            serde_json::from_str(out.lines().last().expect("a summary")).unwrap();
        println!("{kind}: {summary}");
        assert_eq!(
            summary["mode_requests"][0],
            serde_json::json!([1.0, guided]),
            "{summary}"
        );
        assert!(
            summary["setpoints_in_guided"].as_u64().unwrap() >= 20,
            "{summary}"
        );
        assert_eq!(summary["yaw_ignored"], 0, "{summary}");
        assert_eq!(summary["heading_held"], true, "{summary}");
        assert_eq!(summary["setpoints_after_pilot"], 0, "{summary}");
        assert_eq!(summary["mode_requests_after_pilot"], 0, "{summary}");
        let status = overridden.expect("the override on autopilot/vehicle_status");
        assert_eq!(status.autopilot, autopilot);
        assert_eq!(status.override_mode.as_str(), "LOITER");
        assert!(!status.engaged && !status.guided);
    }
}

/// The bridge's reason, as its heartbeats carry it, once it is `wanted`.
fn bridge_reason(
    heartbeats: &mut <IpcBus as Transport>::Subscriber<Heartbeat>,
    wanted: impl Fn(&Heartbeat) -> bool,
) -> Option<Heartbeat> {
    wait_for(GIVE_UP, || {
        let mut seen = None;
        while let Some(h) = heartbeats.try_recv().unwrap() {
            if h.header.source.as_str() == "autopilot" {
                seen = Some(h);
            }
        }
        seen.filter(|h| wanted(h))
    })
}

/// A pymavlink ArduCopter (tests/peers/stream_faults.py) whose gimbal stream is refused, then
/// silent, then a flood of rejected messages, then good: the bridge says `Degraded` with each
/// reason in turn, counts the flood under its own reason, and is `Running` once it is good.
#[test]
fn a_refused_a_silent_and_a_rejected_stream_each_degrade_the_bridge_with_their_reason() {
    let _serial = serial();
    let vehicle = unique_vehicle("stream-faults");
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let mut peer = Running {
        child: Command::new(python())
            .arg(peer_script("stream_faults.py"))
            .arg(port.to_string())
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    };
    let bridge_config = write(
        dir.path(),
        "autopilot.toml",
        format!("connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.2\n"),
    );
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let _bridge = service("trackdrop-autopilot", &vehicle, Some(&bridge_config));
    let mut next_step = || {
        use std::io::Write;
        let stdin = peer.child.stdin.as_mut().unwrap();
        stdin.write_all(b"next\n").unwrap();
        stdin.flush().unwrap();
    };
    let degraded_because =
        |h: &Heartbeat, why: &str| h.state == ServiceState::Degraded && h.reason.as_str() == why;

    let refused = "autopilot refused the GIMBAL_DEVICE_ATTITUDE_STATUS stream: Denied";
    assert!(
        bridge_reason(&mut heartbeats, |h| degraded_because(h, refused)).is_some(),
        "no refusal seen"
    );
    next_step();
    let silent = "no GIMBAL_DEVICE_ATTITUDE_STATUS for 2 s";
    assert!(
        bridge_reason(&mut heartbeats, |h| degraded_because(h, silent)).is_some(),
        "the stream was asked for again and never came, unseen"
    );
    next_step();
    // A second of the flood, counted under its own reason (the heartbeat's first, the most
    // frequent).
    let flood = "every GIMBAL_DEVICE_ATTITUDE_STATUS is rejected";
    let rate_rejected = "GIMBAL_DEVICE_ATTITUDE_STATUS rate with a non-finite value";
    let flooded = bridge_reason(&mut heartbeats, |h| {
        degraded_because(h, flood)
            && h.rejections
                .as_slice()
                .first()
                .is_some_and(|r| r.reason.as_str() == rate_rejected && r.count >= 50)
    });
    assert!(flooded.is_some(), "the flood of rejected statuses unseen");
    next_step();
    let good = bridge_reason(&mut heartbeats, |h| h.state == ServiceState::Running)
        .expect("never running on a good stream");
    assert_eq!(good.reason.as_str(), "");
    drop(peer.child.stdin.take());
    let status = peer.wait_exit(Duration::from_secs(10));
    assert!(status.is_some_and(|s| s.success()), "peer: {status:?}");
    let mut out = String::new();
    std::io::Read::read_to_string(peer.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let summary: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(summary["asked_again"], true, "{summary}");
}

/// A pymavlink PX4 v1.15.4 (tests/peers/px4_autopilot.py, written from PX4's sources) meets
/// the bridge with nothing configured: the bridge knows it from its heartbeat, takes the
/// gimbal manager with its own ids and turns the gimbal by GIMBAL_MANAGER_SET_ATTITUDE (PX4
/// has no receiver for SET_PITCHYAW), streams setpoints for a second before it asks for
/// OFFBOARD and holds it, and follows the gripper's IN_PROGRESS to its final ACCEPTED
/// without sending it again.
#[test]
fn with_px4_the_gimbal_turns_offboard_is_entered_and_held_and_the_gripper_is_followed() {
    let _serial = serial();
    let vehicle = unique_vehicle("px4");
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let mut peer = Running {
        child: Command::new(python())
            .arg(peer_script("px4_autopilot.py"))
            .args([
                &port.to_string(),
                "--gripper-s",
                "1.0",
                "--duration-s",
                "60",
            ])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    };
    let bridge_config = write(
        dir.path(),
        "autopilot.toml",
        format!("connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.2\n"),
    );
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let mut gimbal = bus.subscriber(topics::GIMBAL_STATE).unwrap();
    let mut statuses = bus.subscriber(topics::VEHICLE_STATUS).unwrap();
    let mut payloads = bus.subscriber(topics::PAYLOAD).unwrap();
    let mut rates = test_outbox(&bus, topics::GIMBAL_RATE_COMMAND);
    let mut guidance = test_outbox(&bus, topics::GUIDANCE_SETPOINT);
    let mut release = test_outbox(&bus, topics::RELEASE_COMMAND);
    let _bridge = service("trackdrop-autopilot", &vehicle, Some(&bridge_config));
    assert!(bridge_state(&mut heartbeats, ServiceState::Running));
    let status = latest(&mut statuses, GIVE_UP, |_| true).expect("status");
    assert_eq!(status.autopilot, AutopilotKind::Px4);
    assert_eq!(status.mode.as_str(), "AUTO.LOITER");
    let now = || MonotonicClock.now_ns();

    // The gimbal: 0.2 rad/s of yaw for 2 s. PX4 reports zero rates, so the bridge's come
    // from successive angles.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        let command = GimbalRateCommand {
            mode: GimbalMode::Track,
            yaw_rate_rad_s: 0.2,
            ..Default::default()
        };
        rates.publish(now(), command).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let turning = latest(&mut gimbal, GIVE_UP, |_| true).expect("gimbal state");
    assert!((turning.yaw_rate_rad_s - 0.2).abs() < 0.05, "{turning:?}");
    let hold = GimbalRateCommand {
        mode: GimbalMode::Hold,
        ..Default::default()
    };
    rates.publish(now(), hold).unwrap();

    // Guidance: 2 m/s north at 10 Hz for 4 s. OFFBOARD is asked for after 1.5 s of it,
    // accepted at the first request, and held while the setpoints flow.
    let start = Instant::now();
    let mut offboard_seen = None;
    while start.elapsed() < Duration::from_secs(4) {
        let setpoint = GuidanceSetpoint {
            velocity_ned_m_s: [2.0, 0.0, 0.0],
            yaw_rad: f64::NAN,
            ..Default::default()
        };
        guidance.publish(now(), setpoint).unwrap();
        while let Some(v) = statuses.try_recv().unwrap() {
            if v.guided && offboard_seen.is_none() {
                offboard_seen = Some(start.elapsed());
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let entered = offboard_seen.expect("never in OFFBOARD");
    assert!(
        entered >= Duration::from_millis(1_500),
        "asked before the setpoints streamed: {entered:?}"
    );
    let held = latest(&mut statuses, GIVE_UP, |_| true).unwrap();
    assert_eq!(held.mode.as_str(), "OFFBOARD", "{held:?}");

    // The gripper: IN_PROGRESS, then ACCEPTED a second later (--gripper-s 1).
    release
        .publish(
            now(),
            ReleaseCommand {
                track_id: 3,
                ..Default::default()
            },
        )
        .unwrap();
    let released = latest(&mut payloads, GIVE_UP, |p| {
        p.state == PayloadState::Released
    })
    .expect("the gripper's final answer");
    assert_eq!(released.evidence, ReleaseEvidence::FinalAck, "{released:?}");
    let took_ms = released.released_ns.saturating_sub(released.sent_ns) as f64 * 1e-6;
    // Not before the peer's 1 s gripper timer (an upper bound would time the machine's load).
    assert!(took_ms >= 900.0, "{took_ms} ms");

    drop(peer.child.stdin.take());
    let exit = peer.wait_exit(Duration::from_secs(10));
    assert!(exit.is_some_and(|s| s.success()), "peer: {exit:?}");
    let mut out = String::new();
    std::io::Read::read_to_string(peer.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let summary: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    // What PX4 saw: control taken with our ids, rates by SET_ATTITUDE (none by the message it
    // ignores), OFFBOARD at the first request, one gripper command.
    assert_eq!(summary["gimbal_configure"][0][0], 1.0, "{summary}");
    assert_eq!(summary["gimbal_configure"][0][1], 191.0, "{summary}");
    assert!(
        summary["set_attitude_accepted"].as_u64().unwrap() > 20,
        "{summary}"
    );
    assert_eq!(summary["ignored_287"], 0, "{summary}");
    let yaw_deg = summary["gimbal_deg"][1].as_f64().unwrap();
    assert!((yaw_deg - 0.4f64.to_degrees()).abs() < 5.0, "{summary}");
    let offboard = summary["offboard_requests"].as_array().unwrap();
    assert_eq!(
        offboard[0][1], 0,
        "ACCEPTED at the first request: {summary}"
    );
    assert_eq!(summary["gripper_attempts"], 1, "{summary}");
}
