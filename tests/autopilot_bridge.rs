//! The real autopilot bridge in front of the real simulator over MAVLink on TCP, with the test
//! on the iceoryx2 bus in the pipeline's place: the states it publishes against the simulator's
//! truth, gimbal rates and the release carried out, and a lost link seen as degraded.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, CommandOutcome, GimbalMode, GimbalRateCommand, GpsFix, Heartbeat, LandedState,
    PayloadPhase, PayloadState, ReleaseCommand, ReleaseEvidence, ServiceState, SimTruth, Track,
    TrackStatus, Tracks,
};
use trackdrop_runtime::{Clock, MonotonicClock};

pub(crate) fn write(dir: &Path, name: &str, text: String) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

pub(crate) fn latest<M: trackdrop_messages::Message>(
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

pub(crate) fn bridge_state(
    heartbeats: &mut <IpcBus as Transport>::Subscriber<Heartbeat>,
    wanted: ServiceState,
) -> bool {
    wait_for(GIVE_UP, || {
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
    let (sim_config, bridge_config) = sim_and_bridge(dir.path(), "link_timeout_s = 1.5\n");
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut uav = bus.subscriber(topics::UAV_STATE).unwrap();
    let mut gimbal = bus.subscriber(topics::GIMBAL_STATE).unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let mut payloads = bus.subscriber(topics::PAYLOAD).unwrap();
    let mut acks = bus.subscriber(topics::COMMAND_ACK).unwrap();
    let mut statuses = bus.subscriber(topics::VEHICLE_STATUS).unwrap();
    let mut rates = test_outbox(&bus, topics::GIMBAL_RATE_COMMAND);
    let mut release = test_outbox(&bus, topics::RELEASE_COMMAND);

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
    let first = latest(&mut uav, GIVE_UP, |_| true).expect("UAV state");
    let start = Instant::now();
    let mut stamps_ns = Vec::new();
    let mut worst = (0.0f64, 0.0f64);
    let mut truths: Vec<SimTruth> = Vec::new();
    while start.elapsed() < Duration::from_secs(2) {
        while let Some(t) = truth.try_recv().unwrap() {
            truths.push(t);
        }
        while let Some(s) = uav.try_recv().unwrap() {
            stamps_ns.push(s.header.stamp_ns);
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
    // 50 Hz on the autopilot's clock, which a loaded test thread does not slow down.
    let span_s = (stamps_ns[stamps_ns.len() - 1] - stamps_ns[0]) as f64 * 1e-9;
    let rate_hz = (stamps_ns.len() - 1) as f64 / span_s;
    assert!(stamps_ns.len() >= 10, "{} states in 2 s", stamps_ns.len());
    assert!((40.0..=60.0).contains(&rate_hz), "states at {rate_hz} Hz");
    // GPS bias (0.3 m) and baro bias (0.5 m) sigmas, and 20 ms truth spacing at 6 m/s.
    assert!(worst.0 < 2.5, "position off the truth by {} m", worst.0);
    assert!(worst.1 < 0.05, "attitude off the truth by {} rad", worst.1);

    // Gimbal rates: tilt up at 0.2 rad/s for a second, then hold.
    let before = latest(&mut truth, GIVE_UP, |_| true)
        .unwrap()
        .gimbal_tilt_rad;
    let command = |tilt: f64| GimbalRateCommand {
        mode: if tilt == 0.0 {
            GimbalMode::Hold
        } else {
            GimbalMode::Track
        },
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
    // Held: the tilt stops changing (under 1 mrad in 100 ms) once the servo's lag and the
    // bridge's latency are past.
    let mut previous: Option<(Instant, f64)> = None;
    let after = wait_for(GIVE_UP, || {
        let tilt = latest(&mut truth, GIVE_UP, |_| true)?.gimbal_tilt_rad;
        match previous {
            Some((at, _)) if at.elapsed() < Duration::from_millis(100) => None,
            Some((_, then)) if (tilt - then).abs() < 1e-3 => Some(tilt),
            _ => {
                previous = Some((Instant::now(), tilt));
                None
            }
        }
    })
    .expect("the gimbal holds");
    assert!(
        ((after - before) - 0.2).abs() < 0.06,
        "tilted by {} rad",
        after - before
    );
    let reported = latest(&mut gimbal, GIVE_UP, |_| true).unwrap();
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
    let off = latest(&mut truth, GIVE_UP, |t| t.payload != PayloadPhase::Carried)
        .expect("the payload left the hook");
    // On the bus: the autopilot accepted it at once, and said the load was off only once it
    // was (the simulator's gripper takes its travel time, as ArduPilot's servo does).
    let released = latest(&mut payloads, GIVE_UP, |p| {
        p.state == PayloadState::Released
    })
    .expect("the payload's release on the bus");
    assert_eq!(released.outcome, CommandOutcome::Accepted, "{released:?}");
    assert_eq!(released.evidence, ReleaseEvidence::StatusText);
    assert!(
        released.requested_ns <= released.sent_ns
            && released.sent_ns <= released.answered_ns
            && released.answered_ns <= released.released_ns,
        "{released:?}"
    );
    assert!(
        released.released_ns + 100_000_000 >= off.released_at_ns,
        "released at {} on the bus, {} in truth",
        released.released_ns,
        off.released_at_ns
    );
    let ack = latest(&mut acks, GIVE_UP, |a| a.what.as_str() == "release")
        .expect("the release's COMMAND_ACK on the bus");
    assert_eq!((ack.outcome, ack.attempts), (CommandOutcome::Accepted, 1));
    // The vehicle's status from the simulator's SYS_STATUS, GPS_RAW_INT, BATTERY_STATUS,
    // EXTENDED_SYS_STATE and HOME_POSITION: flying on a draining battery with a 3D fix.
    let status = latest(&mut statuses, GIVE_UP, |v| {
        v.home.known && v.battery.consumed_mah > 0.0 && v.landed != LandedState::Unknown
    })
    .expect("the vehicle's status");
    assert_eq!(status.landed, LandedState::InAir, "{status:?}");
    assert_eq!((status.gps_fix, status.satellites), (GpsFix::Fix3d, 14));
    assert!(
        (14.0..16.9).contains(&status.battery.voltage_v),
        "{status:?}"
    );
    assert!((status.battery.current_a - 18.0).abs() < 1e-9, "{status:?}");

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

/// A pymavlink autopilot (tests/peers/scripted_autopilot.py) streams known states; the test
/// plays the pipeline on the bus. The script checks what reaches it; this side checks the bus.
#[test]
fn a_scripted_pymavlink_autopilot_sees_rates_geo_status_and_a_retried_release() {
    let _serial = serial();
    let vehicle = unique_vehicle("scripted-ap");
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let target_ned = [110.0, -5.0, 0.0];
    let script = Command::new(python())
        .arg(peer_script("scripted_autopilot.py"))
        .arg(port.to_string())
        .args(target_ned.map(|v: f64| v.to_string()))
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut script = Running { child: script };
    let bridge_config = write(
        dir.path(),
        "autopilot.toml",
        format!(
            "connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.2\nlink_timeout_s = 1.0\n\
             command_timeout_s = 0.1\ngeo_status_rate_hz = 10.0\n"
        ),
    );
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut uav = bus.subscriber(topics::UAV_STATE).unwrap();
    let mut gimbal = bus.subscriber(topics::GIMBAL_STATE).unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let mut rates = test_outbox(&bus, topics::GIMBAL_RATE_COMMAND);
    let mut tracks = test_outbox(&bus, topics::TRACKS);
    let mut release = test_outbox(&bus, topics::RELEASE_COMMAND);
    let _bridge = service("trackdrop-autopilot", &vehicle, Some(&bridge_config));
    assert!(bridge_state(&mut heartbeats, ServiceState::Running));

    // The state as the script streams it: attitude (0.1, -0.05, 1.0), NED (10, -5, -20),
    // gimbal pitch -60 degrees from the horizon = 30 degrees from nadir, yaw 0.2.
    let state = latest(&mut uav, GIVE_UP, |_| true).expect("UAV state");
    let [w, x, y, z] = state.ned_from_body_wxyz;
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let expected = nalgebra::UnitQuaternion::from_euler_angles(0.1, -0.05, 1.0);
    assert!(q.angle_to(&expected) < 1e-6, "{:?}", q.euler_angles());
    assert_eq!(state.position_ned_m, [10.0, -5.0, -20.0]);
    assert!(
        (state.latitude_deg - 47.0).abs() < 1e-7 && (state.altitude_amsl_m - 520.0).abs() < 1e-3
    );
    let joints = latest(&mut gimbal, GIVE_UP, |_| true).expect("gimbal state");
    assert!(
        (joints.tilt_rad - 30f64.to_radians()).abs() < 1e-5,
        "{joints:?}"
    );
    assert!((joints.yaw_rad - 0.2).abs() < 1e-5, "{joints:?}");

    let mut primary = Tracks {
        primary_id: 7,
        has_primary: true,
        ..Default::default()
    };
    primary
        .tracks
        .push(Track {
            id: 7,
            status: TrackStatus::Confirmed,
            position_ned_m: target_ned,
            position_cov_m2: [0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.25],
            ..Default::default()
        })
        .unwrap();
    let now = || MonotonicClock.now_ns();
    release
        .publish(
            now(),
            ReleaseCommand {
                track_id: 7,
                ..Default::default()
            },
        )
        .unwrap();
    // Commands at the pipeline's rate until the script has seen everything and gone quiet.
    let went_quiet = wait_for(GIVE_UP, || {
        rates
            .publish(
                now(),
                GimbalRateCommand {
                    mode: GimbalMode::Track,
                    yaw_rate_rad_s: 0.1,
                    tilt_rate_rad_s: -0.2,
                    ..Default::default()
                },
            )
            .unwrap();
        tracks.publish(now(), primary).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let mut silent = false;
        while let Some(h) = heartbeats.try_recv().unwrap() {
            silent |= h.header.source.as_str() == "autopilot"
                && h.state == ServiceState::Degraded
                && h.reason
                    .as_str()
                    .starts_with("no heartbeat from the autopilot for");
        }
        silent.then_some(())
    });
    assert!(
        went_quiet.is_some(),
        "the bridge never noticed the silent autopilot"
    );
    let status = script.wait_exit(Duration::from_secs(10));
    assert!(status.is_some_and(|s| s.success()), "script: {status:?}");
    let mut out = String::new();
    std::io::Read::read_to_string(script.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a summary")).unwrap();
    assert_eq!(summary["all_seen"], true, "{summary}");
    let mut streams: Vec<i64> = summary["intervals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i[0].as_i64().unwrap())
        .collect();
    streams.sort();
    streams.dedup();
    // The pipeline's four, then the vehicle's status (SYS_STATUS, GPS_RAW_INT, BATTERY_STATUS,
    // EXTENDED_SYS_STATE, HOME_POSITION, GPS_GLOBAL_ORIGIN).
    assert_eq!(
        streams,
        vec![1, 24, 30, 32, 33, 49, 147, 242, 245, 285],
        "{summary}"
    );
    // ArduPilot's servo mount takes the pitch rate in the earth frame and takes the vehicle's
    // lean out itself (`pitch cos(yaw) - roll sin(yaw)` of the script's attitude, rotated to
    // the gimbal's yaw 0.2): the bridge adds the lean's rate to the joint rate it wants.
    let (roll, pitch, gimbal_yaw, yaw_rate) = (0.1f64, -0.05f64, 0.2f64, 0.1f64);
    let lean_rate = -(pitch * gimbal_yaw.sin() + roll * gimbal_yaw.cos()) * yaw_rate;
    let pitch_rate = summary["rates"][0].as_f64().unwrap();
    assert!((pitch_rate - (-0.2 + lean_rate)).abs() < 1e-6, "{summary}");
    assert_eq!(summary["rates"][1], serde_json::json!(0.1f32));
    assert_eq!(summary["gimbal_control"], -2.0, "primary control taken");
    let geo = &summary["geo"];
    assert!(geo["dlat_deg"].as_f64().unwrap().abs() < 2e-7, "{geo}");
    assert!(geo["dlon_deg"].as_f64().unwrap().abs() < 2e-7, "{geo}");
    assert!(geo["dalt_m"].as_f64().unwrap().abs() < 0.01, "{geo}");
    assert_eq!(geo["h_acc"], 0.5);
    assert_eq!(
        summary["gripper_attempts"], 2,
        "acknowledged on the retry, no more"
    );
    assert_eq!(summary["time_answered"], true, "{summary}");
}

/// The link to the autopilot flaps: four connections of 0.8 s, each followed by 0.6 s with the
/// port closed. The bridge rejoins every time and asks for the streams again, state resumes
/// each time, it is degraded while the link is down, and a release decided during an outage is
/// dropped (counted) rather than sent late when the link returns; one decided while the link is
/// up goes out once.
#[test]
fn a_flapping_link_is_rejoined_every_time_and_a_release_it_could_not_send_in_time_is_dropped() {
    let _serial = serial();
    let vehicle = unique_vehicle("flapping-ap");
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cycles = 4;
    let mut script = Running {
        child: Command::new(python())
            .arg(peer_script("flapping_autopilot.py"))
            .args([
                port.to_string(),
                cycles.to_string(),
                "0.8".into(),
                "0.6".into(),
            ])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    };
    let (lines_tx, lines) = std::sync::mpsc::channel::<String>();
    let stdout = script.child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufRead::lines(std::io::BufReader::new(stdout)) {
            let Ok(line) = line else { return };
            if lines_tx.send(line).is_err() {
                return;
            }
        }
    });
    let next_line = |wanted: &str| -> String {
        let line = lines
            .recv_timeout(Duration::from_secs(20))
            .unwrap_or_else(|e| panic!("waiting for `{wanted}`: {e}"));
        assert!(
            line.starts_with(wanted),
            "expected `{wanted}`, got `{line}`"
        );
        line
    };
    let bridge_config = write(
        dir.path(),
        "autopilot.toml",
        format!(
            "connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.1\nlink_timeout_s = 0.3\n\
             command_timeout_s = 0.1\nrelease_valid_s = 0.15\ngeo_status_rate_hz = 0.0\n"
        ),
    );
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut uav = bus.subscriber(topics::UAV_STATE).unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let mut release = test_outbox(&bus, topics::RELEASE_COMMAND);
    let bridge = service("trackdrop-autopilot", &vehicle, Some(&bridge_config));
    // The connections whose state reached the bus (each script connection flies at its own
    // north), and the bridge's states. `drain` says whether connection `number`'s has.
    let mut norths = std::collections::BTreeSet::new();
    let mut states = Vec::new();
    let mut drain = |heartbeats: &mut <IpcBus as Transport>::Subscriber<Heartbeat>, number| {
        while let Some(s) = uav.try_recv().unwrap() {
            norths.insert(s.position_ned_m[0] as i64);
        }
        while let Some(h) = heartbeats.try_recv().unwrap() {
            if h.header.source.as_str() == "autopilot" {
                states.push(h.state);
            }
        }
        norths.contains(&number)
    };
    let mut rejected_before_outage_release = 0;
    for number in 1..=cycles {
        next_line(&format!("up {number}"));
        if number == cycles {
            // Up, and the bridge hears it (this connection's state is on the bus): this
            // release goes out once.
            let heard = wait_for(GIVE_UP, || {
                drain(&mut heartbeats, i64::from(number)).then_some(())
            });
            assert!(heard.is_some(), "no state from connection {number}");
            let now = MonotonicClock.now_ns();
            release.publish(now, ReleaseCommand::default()).unwrap();
        }
        next_line(&format!("down {number}"));
        drain(&mut heartbeats, 0);
        if number == 2 {
            rejected_before_outage_release = last_counters(&mut heartbeats).rejected;
            let now = MonotonicClock.now_ns();
            release.publish(now, ReleaseCommand::default()).unwrap();
        }
    }
    let summary: serde_json::Value = serde_json::from_str(&next_line("[")).unwrap();
    assert_eq!(
        script
            .wait_exit(Duration::from_secs(5))
            .map(|s| s.success()),
        Some(true)
    );
    drain(&mut heartbeats, 0);

    assert_eq!(
        norths,
        (1..=cycles).map(i64::from).collect(),
        "state resumed after every outage"
    );
    assert!(states.contains(&ServiceState::Degraded) && states.contains(&ServiceState::Running));
    for (number, connection) in summary.as_array().unwrap().iter().enumerate() {
        let mut streams: Vec<i64> = connection["intervals"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i.as_i64().unwrap())
            .collect();
        streams.sort();
        streams.dedup();
        assert_eq!(
            streams,
            vec![1, 24, 30, 32, 33, 49, 147, 242, 245, 285],
            "connection {}: {summary}",
            number + 1
        );
        let releases = if number + 1 == cycles as usize { 1 } else { 0 };
        assert_eq!(
            connection["grippers"],
            releases,
            "connection {}: {summary}",
            number + 1
        );
    }
    assert!(alive(bridge.pid()), "the bridge survived the flapping");
    let after = wait_for(GIVE_UP, || {
        let c = last_counters(&mut heartbeats);
        (c.rejected > rejected_before_outage_release).then_some(c)
    });
    assert!(
        after.is_some(),
        "the release that could not go out was counted"
    );
}

/// The bridge's counters in its latest heartbeat.
pub(crate) fn last_counters(
    heartbeats: &mut <IpcBus as Transport>::Subscriber<Heartbeat>,
) -> trackdrop_messages::Counters {
    let beat = latest(heartbeats, GIVE_UP, |h| {
        h.header.source.as_str() == "autopilot"
    })
    .expect("a heartbeat from the bridge");
    beat.counters
}
