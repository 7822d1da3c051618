//! The recorder service on the real bus, and `trackdrop report` on a log with known contents.

use std::process::Command;
use std::time::Duration;

use crate::common::*;
use opencv::core::Vector;
use opencv::imgcodecs;
use opencv::prelude::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{FramePublisher, Subscriber, Transport};
use trackdrop_messages::{
    topics, CommandAck, CommandOutcome, Detections, FixedStr, FrameHeader, GimbalMode,
    GimbalRateCommand, Header, Name, PayloadPhase, PayloadState, PayloadStatus, PixelEncoding,
    PlannerState, ReleaseCommand, ReleaseEvidence, ReleasePlan, SimTruth, UavState,
};
use trackdrop_record::{LogReader, LogWriter, FRAME_TOPIC, IMAGE_TOPIC};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

fn logs_in(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut logs: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    logs.sort();
    logs
}

/// The recorder on `vehicle`, once its first log file exists in `logs` and it has subscribed.
fn start_recorder(vehicle: &str, config: &std::path::Path, logs: &std::path::Path) -> Running {
    let bus = IpcBus::open(vehicle, "test-beats").unwrap();
    let mut beats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let recorder = service("trackdrop-recorder", vehicle, Some(config));
    assert!(
        first_file_in(logs, Duration::from_secs(5)).is_some(),
        "no log file"
    );
    assert!(
        wait_running(&mut beats, &["recorder"], Duration::from_secs(20)),
        "the recorder running"
    );
    recorder
}

/// The topics of the records in the log at `path` so far (a log being written reads up to
/// its last flush).
fn topics_in(path: &std::path::Path) -> Vec<String> {
    let mut topics = Vec::new();
    if let Ok(reader) = LogReader::open(path) {
        let _ = reader.for_each(|topic, _, _, _| topics.push(topic.to_owned()));
    }
    topics
}

/// The i-th of the UAV states a test publishes: its north position is i.
fn state(i: u32) -> UavState {
    UavState {
        position_ned_m: [f64::from(i), 0.0, -20.0],
        ..Default::default()
    }
}

/// Publishes 50 UAV states and 6 frames, then stops the recorder with `signal`; returns what
/// the log holds per topic.
fn record_and_stop(signal: i32) -> (Vec<(String, Vec<u8>)>, Option<String>) {
    let _serial = serial();
    let vehicle = unique_vehicle("recorder");
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("recorder.toml");
    std::fs::write(
        &config,
        format!(
            "dir = \"{}\"\nimage_every = 2\nflush_s = 0.1\n",
            dir.path().join("log").display()
        ),
    )
    .unwrap();
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut states = Outbox::new(
        bus.publisher(topics::UAV_STATE).unwrap(),
        Name::new("autopilot").unwrap(),
        SharedCounters::default(),
    );
    let (w, h) = (64u32, 48u32);
    let mut frames = bus
        .frame_publisher(topics::CAMERA_FRAME, (w * h * 3) as usize)
        .unwrap();
    let recorder = start_recorder(&vehicle, &config, &dir.path().join("log"));
    for i in 0..50 {
        states.publish(MonotonicClock.now_ns(), state(i)).unwrap();
        if i % 8 == 0 {
            let header = FrameHeader::packed(
                Header {
                    stamp_ns: 1_000 + i as u64,
                    seq: i as u64 / 8,
                    ..Default::default()
                },
                w,
                h,
                PixelEncoding::Bgr8,
            );
            frames.publish_with(header, |_, px| px.fill(200)).unwrap();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // Stopped only once the 50 states are on disk, flushed.
    let log = first_file_in(&dir.path().join("log"), Duration::from_secs(1)).unwrap();
    let flushed = wait_for(GIVE_UP, || {
        let states = topics_in(&log)
            .iter()
            .filter(|t| *t == "autopilot/uav_state")
            .count();
        (states == 50).then_some(())
    });
    assert!(flushed.is_some(), "the 50 states flushed");
    let mut recorder = recorder;
    recorder.signal(signal);
    recorder.wait_exit(Duration::from_secs(5)).expect("stopped");
    let logs = logs_in(&dir.path().join("log"));
    assert_eq!(logs.len(), 1, "{logs:?}");
    let mut seen = Vec::new();
    let summary = LogReader::open(&logs[0])
        .unwrap()
        .for_each(|topic, _, _, data| seen.push((topic.to_owned(), data.to_vec())))
        .unwrap();
    (seen, summary.truncated)
}

#[test]
fn the_recorder_logs_messages_and_frames_and_closes_the_file_on_sigterm() {
    let (seen, truncated) = record_and_stop(libc::SIGTERM);
    assert_eq!(truncated, None, "a stopped recorder finishes its file");
    let states: Vec<serde_json::Value> = seen
        .iter()
        .filter(|(t, _)| t == "autopilot/uav_state")
        .map(|(_, d)| serde_json::from_slice(d).unwrap())
        .collect();
    assert_eq!(states.len(), 50);
    for (i, s) in states.iter().enumerate() {
        assert_eq!(s["position_ned_m"][0], i as f64);
        assert_eq!(s["header"]["source"], "autopilot");
    }
    let frames = seen.iter().filter(|(t, _)| t == FRAME_TOPIC).count();
    let images: Vec<&Vec<u8>> = seen
        .iter()
        .filter(|(t, _)| t == IMAGE_TOPIC)
        .map(|(_, d)| d)
        .collect();
    assert_eq!(
        (frames, images.len()),
        (7, 4),
        "every frame, every second one as JPEG"
    );
    let image: serde_json::Value = serde_json::from_slice(images[0]).unwrap();
    use base64::Engine;
    let jpeg = base64::engine::general_purpose::STANDARD
        .decode(image["data"].as_str().unwrap())
        .unwrap();
    let decoded =
        imgcodecs::imdecode(&Vector::<u8>::from_slice(&jpeg), imgcodecs::IMREAD_COLOR).unwrap();
    assert_eq!((decoded.cols(), decoded.rows()), (64, 48));
    let px = decoded.at_2d::<opencv::core::Vec3b>(10, 10).unwrap();
    assert!(px[0].abs_diff(200) <= 2, "{px:?}");
    assert_eq!(image["format"], "jpeg");
}

#[test]
fn a_sigkilled_recorder_leaves_a_log_readable_up_to_its_last_flush() {
    let (seen, truncated) = record_and_stop(libc::SIGKILL);
    let states = seen
        .iter()
        .filter(|(t, _)| t == "autopilot/uav_state")
        .count();
    // Everything published more than a flush period before the kill is on disk.
    assert_eq!(states, 50, "truncated: {truncated:?}");
}

/// A log with a known engagement: the report must read its timeline, miss and latencies.
#[test]
fn the_report_reads_the_timeline_the_miss_and_the_latency_from_a_log() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.mcap");
    let mut log = LogWriter::create(&path, 1 << 16).unwrap();
    let ms = 1_000_000u64;
    let header = |stamp_ns: u64| Header {
        stamp_ns,
        ..Default::default()
    };
    // 100 frames at 15 Hz: captured at t, on the bus at t + 30 ms; the gimbal commands the
    // observation 4 ms (even frames) or 6 ms (odd) after the frame reached the bus.
    for i in 0..100u64 {
        let capture = 1_000 * ms + i * 66 * ms;
        let frame = FrameHeader {
            published_ns: capture + 30 * ms,
            ..FrameHeader::packed(
                Header {
                    seq: i,
                    ..header(capture)
                },
                64,
                48,
                PixelEncoding::Bgr8,
            )
        };
        if i != 40 {
            log.frame(0, &frame).unwrap();
        }
        // The detector skipped every tenth frame (it was behind).
        if i % 10 != 5 {
            let detections = Detections {
                header: header(capture),
                ..Default::default()
            };
            log.message(topics::DETECTIONS.name(), 0, &detections)
                .unwrap();
        }
        let delay = if i % 2 == 0 { 4 } else { 6 };
        let command = GimbalRateCommand {
            header: header(capture + (30 + delay) * ms),
            mode: GimbalMode::Track,
            track_update_ns: capture,
            ..Default::default()
        };
        log.message(topics::GIMBAL_RATE_COMMAND.name(), 0, &command)
            .unwrap();
        // A later command on the same observation does not count again.
        let repeat = GimbalRateCommand {
            header: header(capture + 50 * ms),
            ..command
        };
        log.message(topics::GIMBAL_RATE_COMMAND.name(), 0, &repeat)
            .unwrap();
    }
    let plan = ReleasePlan {
        header: header(4_000 * ms),
        state: PlannerState::Armed,
        predicted_impact_ned_m: [40.0, 1.0, 0.0],
        predicted_miss_m: 0.1,
        predicted_cep_m: 0.3,
        ..Default::default()
    };
    log.message(topics::RELEASE_PLAN.name(), 0, &plan).unwrap();
    let release = ReleaseCommand {
        header: header(4_500 * ms),
        track_id: 2,
        ..Default::default()
    };
    log.message(topics::RELEASE_COMMAND.name(), 0, &release)
        .unwrap();
    // The autopilot accepted it on the second attempt at 4.55 s and said the load was off at
    // 5.05 s, 550 ms after the command.
    let accepted = CommandAck {
        header: header(4_550 * ms),
        what: FixedStr::new("release").unwrap(),
        outcome: CommandOutcome::Accepted,
        attempts: 2,
    };
    log.message(topics::COMMAND_ACK.name(), 0, &accepted)
        .unwrap();
    let released = PayloadStatus {
        header: header(5_060 * ms),
        state: PayloadState::Released,
        requested_ns: 4_500 * ms,
        sent_ns: 4_500 * ms,
        answered_ns: 4_550 * ms,
        released_ns: 5_050 * ms,
        evidence: ReleaseEvidence::StatusText,
        ..Default::default()
    };
    log.message(topics::PAYLOAD.name(), 0, &released).unwrap();
    let truth = SimTruth {
        header: header(6_500 * ms),
        payload: PayloadPhase::Landed,
        payload_ned_m: [40.3, 1.4, 0.0],
        target_at_impact_ned_m: [40.0, 1.0, 0.0],
        miss_m: 0.5,
        ..Default::default()
    };
    log.message(topics::SIM_TRUTH.name(), 0, &truth).unwrap();
    log.finish().unwrap();

    let output = Command::new(bin("trackdrop"))
        .arg("report")
        .arg(&path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{text}");
    assert!(text.contains("| 3.50 | release | track 2 |"), "{text}");
    assert!(text.contains("| 5.50 | impact | miss 0.50 m |"), "{text}");
    assert!(
        text.contains("| 3.55 | release accepted by the autopilot | Accepted, 2 sent |"),
        "{text}"
    );
    assert!(
        text.contains(
            "| 4.05 | payload released (autopilot) | StatusText, 550 ms after the command |"
        ),
        "{text}"
    );
    assert!(text.contains("| release | Accepted | 1 |"), "{text}");
    assert!(text.contains("**MISS DISTANCE 0.50 m**"), "{text}");
    assert!(
        text.contains("predicted impact   (40.00, 1.00) m NE"),
        "{text}"
    );
    // Frame 40 is missing from the log, so 99 bus latencies are known: 49 of 4 ms and 50 of
    // 6 ms, whose nearest-rank median is the 50th value, 6 ms.
    assert!(
        text.contains("| frame on the bus -> gimbal command | 99 | 6.00 | 6.00 | 6.00 | 6.00 |"),
        "{text}"
    );
    assert!(
        text.contains(
            "| capture -> frame on the bus (camera) | 99 | 30.00 | 30.00 | 30.00 | 30.00 |"
        ),
        "{text}"
    );
    assert!(
        text.contains("Frames: 99 recorded of 100 published (1 missing from the log)."),
        "{text}"
    );
    assert!(
        text.contains("Detector: processed 89 of the 99 recorded frames (10 skipped, 10.10%)."),
        "{text}"
    );
    assert!(std::fs::read_to_string(path.with_extension("md"))
        .unwrap()
        .contains("MISS DISTANCE"));
}

#[test]
fn the_recorder_rotates_files_by_age_and_loses_nothing_between_them() {
    let _serial = serial();
    let vehicle = unique_vehicle("rotate");
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("log");
    let config = dir.path().join("recorder.toml");
    std::fs::write(
        &config,
        format!(
            "dir = \"{}\"\nrotate_s = 0.4\ntopics = [\"autopilot/uav_state\"]\n",
            logs.display()
        ),
    )
    .unwrap();
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut states = Outbox::new(
        bus.publisher(topics::UAV_STATE).unwrap(),
        Name::new("autopilot").unwrap(),
        SharedCounters::default(),
    );
    let mut recorder = start_recorder(&vehicle, &config, &logs);
    for i in 0..150 {
        states.publish(MonotonicClock.now_ns(), state(i)).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    // Stopped once it has taken all 150, as its heartbeat counts them.
    let bus_beats = IpcBus::open(&vehicle, "test-counts").unwrap();
    let mut beats = bus_beats.subscriber(topics::HEARTBEAT).unwrap();
    let taken = wait_for(GIVE_UP, || {
        std::iter::from_fn(|| beats.try_recv().unwrap())
            .any(|b| b.header.source.as_str() == "recorder" && b.counters.received >= 150)
            .then_some(())
    });
    assert!(taken.is_some(), "the recorder took all 150 states");
    recorder.signal(libc::SIGTERM);
    recorder.wait_exit(Duration::from_secs(5)).expect("stopped");
    let files = logs_in(&logs);
    assert!(files.len() >= 4, "{} files in about 2 s", files.len());
    let mut positions = Vec::new();
    for file in &files {
        let summary = LogReader::open(file)
            .unwrap()
            // The states' own channel (beside it, what Foxglove draws of them).
            .for_each(|topic, _, _, data| {
                if topic == topics::UAV_STATE.name() {
                    let s: serde_json::Value = serde_json::from_slice(data).unwrap();
                    positions.push(s["position_ned_m"][0].as_f64().unwrap());
                }
            })
            .unwrap();
        assert_eq!(
            summary.truncated,
            None,
            "{} was not finished",
            file.display()
        );
    }
    let expected: Vec<f64> = (0..150).map(f64::from).collect();
    assert_eq!(
        positions, expected,
        "every state once, in order, across the files"
    );
}
