//! A flight log made by the real recorder while the real fusion service tracks observations
//! the test publishes; then the log replayed: offline through fusion, where every recorded
//! track message must come out bit for bit, and back onto a bus, where every message must
//! arrive as it was recorded.

use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, Name, Observation, PlatformFeatures};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

/// Observations of a target moving north at 2 m/s, with a deterministic wobble as noise.
fn observation(k: u64, stamp_ns: u64) -> Observation {
    let t = k as f64 / 15.0;
    let wobble = ((k * 7919) % 13) as f64 / 13.0 - 0.5;
    Observation {
        point_ned_m: [2.0 * t + 0.3 * wobble, 1.0 - 0.2 * wobble, 0.0],
        camera_ned_m: [-20.0 + 6.0 * t, 0.0, -20.0],
        features: PlatformFeatures {
            pitch_rate_rad_s: 0.01 * wobble,
            gimbal_rate_rad_s: 0.1,
            height_m: 20.0,
            los_elevation_rad: 0.8,
            ground_speed_m_s: 6.0,
        },
        frame_seq: k,
        confidence: 0.9,
        ..Observation {
            header: trackdrop_messages::Header {
                stamp_ns,
                ..Default::default()
            },
            ..Default::default()
        }
    }
}

/// Records 4 s of fusion at work; returns the log's path (in `dir`).
fn record_fusion(dir: &std::path::Path) -> std::path::PathBuf {
    let vehicle = unique_vehicle("replay-rec");
    let config = dir.join("recorder.toml");
    let logs = dir.join("log");
    std::fs::write(&config, format!("dir = \"{}\"\n", logs.display())).unwrap();
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut out = Outbox::new(
        bus.publisher(topics::OBSERVATIONS).unwrap(),
        Name::new("geolocator").unwrap(),
        SharedCounters::default(),
    );
    let mut beats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let mut tracks = bus.subscriber(topics::TRACKS).unwrap();
    let mut recorder = service("trackdrop-recorder", &vehicle, Some(&config));
    let _fusion = service("trackdrop-fusion", &vehicle, None);
    let started = first_file_in(&logs, Duration::from_secs(5));
    assert!(started.is_some(), "no log file");
    // Both subscribed before the first observation (fusion's inputs must be whole).
    assert!(
        wait_running(&mut beats, &["recorder", "fusion"], Duration::from_secs(20)),
        "recorder and fusion running"
    );
    let start = Instant::now();
    let mut k = 0;
    while start.elapsed() < Duration::from_secs(4) {
        // Captured 40 ms before it is published, as a geolocated frame is.
        let stamp = MonotonicClock.now_ns() - 40_000_000;
        out.publish(stamp, observation(k, stamp)).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(66));
    }
    // Fusion has taken the last observation once its tracks say so; the recorder has them all
    // once it has the tracks that followed.
    let taken = wait_for(GIVE_UP, || {
        std::iter::from_fn(|| tracks.try_recv().unwrap())
            .any(|t| t.observations_taken == k)
            .then_some(())
    });
    assert!(taken.is_some(), "fusion took all {k} observations");
    recorder.signal(libc::SIGTERM);
    recorder
        .wait_exit(Duration::from_secs(5))
        .expect("recorder stopped");
    let mut found: Vec<_> = std::fs::read_dir(&logs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(found.len(), 1);
    found.remove(0)
}

#[test]
fn a_recorded_flight_replays_through_fusion_bit_for_bit_and_back_onto_a_bus() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let log = record_fusion(dir.path());

    let check = Command::new(bin("trackdrop"))
        .arg("replay")
        .arg(&log)
        .arg("--check-fusion")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    // 4 s at 15 Hz of observations, tracks on each and at 20 Hz between.
    let counts: Vec<usize> = text
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|n| n.parse().ok())
        .collect();
    let [observations, same, checked, undecodable] = counts[..] else {
        panic!("{text}")
    };
    assert!(observations >= 55, "{text}");
    assert!(
        same == checked && checked >= 80 && undecodable == 0,
        "{text}"
    );

    // The same log onto another vehicle's bus: the observations arrive as recorded.
    let vehicle = unique_vehicle("replay-play");
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut replayed = bus.subscriber(topics::OBSERVATIONS).unwrap();
    // At 4x the recorded pace, read while it plays (a publisher's samples go with its process).
    let mut player = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["replay", "--speed", "4", "--vehicle", &vehicle])
            .args(["--topic", topics::OBSERVATIONS.name()])
            .arg(&log),
    );
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        while let Some(o) = replayed.try_recv().unwrap() {
            got.push(o);
        }
        if let Some(status) = player.child.try_wait().unwrap() {
            assert!(status.success());
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    while let Some(o) = replayed.try_recv().unwrap() {
        got.push(o);
    }
    assert_eq!(got.len(), observations, "every observation, none twice");
    for (k, o) in got.iter().enumerate() {
        let expected = observation(k as u64, o.header.stamp_ns);
        assert_eq!(o.header.seq, k as u64);
        assert_eq!(o.header.source.as_str(), "geolocator");
        assert_eq!(o.point_ned_m, expected.point_ned_m, "bit for bit");
        assert_eq!(o.features, expected.features);
    }

    // And `fuse` reads the log's observations directly.
    let fused = Command::new(bin("trackdrop"))
        .args(["fuse", "--filter", "kf", "--input"])
        .arg(&log)
        .output()
        .unwrap();
    assert!(fused.status.success());
    let lines = String::from_utf8_lossy(&fused.stdout).lines().count();
    assert_eq!(lines, observations);
}
