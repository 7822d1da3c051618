//! The camera service as a process on the real bus: a video file becomes frames in order at
//! the file's rate, a missing device leaves the service up, degraded, retrying, and a frozen
//! camera (the same image over and over) is caught, counted and reopened.

use std::time::{Duration, Instant};

use crate::common::*;
use opencv::core::{Mat, Scalar, Size, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio::VideoWriter;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{FrameSubscriber, Subscriber, Transport};
use trackdrop_messages::{topics, ServiceState};

const FRAMES: u8 = 30;

/// Frame i of the clip is grey level `level(i)`, at 25 frames per second.
fn write_clip(path: &std::path::Path, level: impl Fn(u8) -> f64) {
    let fourcc = VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut writer = VideoWriter::new(
        path.to_str().unwrap(),
        fourcc,
        25.0,
        Size::new(64, 48),
        true,
    )
    .unwrap();
    for i in 0..FRAMES {
        let image =
            Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(level(i))).unwrap();
        writer.write(&image).unwrap();
    }
}

#[test]
fn a_video_file_is_published_frame_by_frame_at_its_rate() {
    let _serial = serial();
    let vehicle = unique_vehicle("camera-file");
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip.avi");
    write_clip(&clip, |i| f64::from(i) * 8.0);
    let config = dir.path().join("camera.toml");
    std::fs::write(
        &config,
        format!(
            "latency_s = 0.01\nsource = {{ kind = \"file\", path = \"{}\", loop = false }}\n",
            clip.display()
        ),
    )
    .unwrap();
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut frames = bus.frame_subscriber(topics::CAMERA_FRAME).unwrap();
    let mut camera = service("trackdrop-camera", &vehicle, Some(&config));

    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while seen.len() < usize::from(FRAMES) && Instant::now() < deadline {
        while let Some(frame) = frames
            .try_recv_with(|header, pixels| {
                let centre = ((24 * header.width_px + 32) * 3) as usize;
                (*header, pixels[centre])
            })
            .unwrap()
        {
            seen.push(frame);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let status = camera.wait_exit(Duration::from_secs(5));
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    assert_eq!(seen.len(), usize::from(FRAMES));
    for (i, (header, level)) in seen.iter().enumerate() {
        assert_eq!(header.header.seq, i as u64);
        assert_eq!((header.width_px, header.height_px), (64, 48));
        assert!(level.abs_diff(8 * i as u8) <= 2, "frame {i}: level {level}");
    }
    let span_s = (seen.last().unwrap().0.header.stamp_ns - seen[0].0.header.stamp_ns) as f64 * 1e-9;
    let period_s = span_s / f64::from(FRAMES - 1);
    assert!((period_s - 0.04).abs() < 0.005, "period {period_s} s");
}

#[test]
fn a_missing_device_degrades_the_service_and_it_keeps_retrying() {
    let _serial = serial();
    let vehicle = unique_vehicle("camera-missing");
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("camera.toml");
    std::fs::write(
        &config,
        "retry_s = 0.2\nsource = { kind = \"v4l2\", device = \"/dev/video-not-there\" }\n",
    )
    .unwrap();
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut beats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let camera = service("trackdrop-camera", &vehicle, Some(&config));
    let degraded = wait_for(GIVE_UP, || {
        std::iter::from_fn(|| beats.try_recv().unwrap())
            .any(|b| b.state == ServiceState::Degraded)
            .then_some(())
    });
    assert!(degraded.is_some(), "no degraded heartbeat");
    // Retrying every 0.2 s, it is still there and still says why three heartbeats later.
    let mut later = 0;
    let kept_on = wait_for(GIVE_UP, || {
        later += std::iter::from_fn(|| beats.try_recv().unwrap())
            .filter(|b| b.state == ServiceState::Degraded)
            .count();
        (later >= 3).then_some(())
    });
    assert!(kept_on.is_some(), "the camera service went quiet");
    assert!(alive(camera.pid()), "the camera service gave up");
}

/// A clip of one unchanging image plays like a camera stuck on its last buffer: five frames go
/// out, the sixth is refused and counted, the source is reopened (degraded meanwhile), and the
/// same happens again, so at most five stale frames reach the detector per opening.
#[test]
fn a_frozen_camera_is_counted_and_reopened_and_its_stale_frames_stop() {
    let _serial = serial();
    let vehicle = unique_vehicle("camera-frozen");
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("frozen.avi");
    write_clip(&clip, |_| 100.0);
    let config = dir.path().join("camera.toml");
    std::fs::write(
        &config,
        format!(
            "retry_s = 0.3\nfrozen_after_frames = 5\n\
             source = {{ kind = \"file\", path = \"{}\", loop = false }}\n",
            clip.display()
        ),
    )
    .unwrap();
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut frames = bus.frame_subscriber(topics::CAMERA_FRAME).unwrap();
    let mut beats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let camera = service("trackdrop-camera", &vehicle, Some(&config));

    let (mut seqs, mut degraded, mut rejected) = (Vec::new(), false, 0);
    let deadline = Instant::now() + Duration::from_secs(10);
    while seqs.len() < 10 && Instant::now() < deadline {
        while let Some(seq_and_stamp) = frames
            .try_recv_with(|h, _| (h.header.seq, h.header.stamp_ns))
            .unwrap()
        {
            seqs.push(seq_and_stamp);
        }
        while let Some(beat) = beats.try_recv().unwrap() {
            degraded |= beat.state == ServiceState::Degraded;
            rejected = rejected.max(beat.counters.rejected);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let numbers: Vec<u64> = seqs.iter().map(|(seq, _)| *seq).collect();
    assert_eq!(numbers, (0..10).collect::<Vec<u64>>());
    // 40 ms apart within an opening; the retry's 300 ms between the fifth and the sixth. The
    // camera's own stamps, which the test thread's polling on a loaded machine does not delay.
    let gap = |k: usize| Duration::from_nanos(seqs[k + 1].1 - seqs[k].1);
    // The bounds leave a loaded machine room: a frame late by 200 ms still tells the two apart.
    assert!(gap(4) >= Duration::from_millis(280), "{:?}", gap(4));
    assert!((0..4)
        .chain(5..9)
        .all(|k| gap(k) < Duration::from_millis(250)));
    assert!(degraded, "no degraded heartbeat while reopening");
    let counted = wait_for(GIVE_UP, || {
        std::iter::from_fn(|| beats.try_recv().unwrap())
            .any(|b| b.counters.rejected >= 2)
            .then_some(())
    });
    assert!(counted.is_some() || rejected >= 2, "each freeze is counted");
    assert!(alive(camera.pid()));
}

/// The camera service under the supervisor, SIGKILLed mid-stream (the chaos test's row for the
/// camera, which the SIL has not: there the simulator is the camera): a new process is beating
/// and frames flow again. The times are printed for the chaos table.
#[test]
fn a_sigkilled_camera_is_restarted_and_streams_again() {
    let _serial = serial();
    let vehicle = unique_vehicle("camera-chaos");
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip.avi");
    write_clip(&clip, |i| f64::from(i) * 8.0);
    let config = dir.path().join("camera.toml");
    std::fs::write(
        &config,
        format!(
            "source = {{ kind = \"file\", path = \"{}\", loop = true }}\n",
            clip.display()
        ),
    )
    .unwrap();
    let deploy = deploy_file(
        dir.path(),
        &vehicle,
        "health_period_ms = 50\nheartbeat_timeout_ms = 600\nstop_grace_ms = 2000",
        &format!(
            "[[service]]\nname = \"camera\"\nbinary = \"trackdrop-camera\"\nconfig = \"{}\"\nrestart = \"always\"\n",
            config.display()
        ),
    );
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut frames = bus.frame_subscriber(topics::CAMERA_FRAME).unwrap();
    let mut beats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let _supervisor = Running::spawn(
        std::process::Command::new(bin("trackdrop"))
            .arg("run")
            .arg(&deploy),
    );
    let camera_pid =
        |beats: &mut <IpcBus as Transport>::Subscriber<trackdrop_messages::Heartbeat>| {
            std::iter::from_fn(|| beats.try_recv().unwrap())
                .filter(|b| b.header.source.as_str() == "camera")
                .last()
                .map(|b| b.pid)
        };
    let old = wait_for(GIVE_UP, || {
        frames.try_recv_with(|_, _| ()).unwrap()?;
        camera_pid(&mut beats)
    })
    .expect("the camera never streamed");

    let killed = Instant::now();
    kill(old, libc::SIGKILL);
    wait_for(GIVE_UP, || camera_pid(&mut beats).filter(|pid| *pid != old))
        .expect("no new camera process");
    let back = killed.elapsed();
    while frames.try_recv_with(|_, _| ()).unwrap().is_some() {}
    wait_for(GIVE_UP, || frames.try_recv_with(|_, _| ()).unwrap())
        .expect("no frame from the new camera");
    let streaming = killed.elapsed();
    eprintln!(
        "camera back {} ms, streaming {} ms after SIGKILL",
        back.as_millis(),
        streaming.as_millis()
    );
}
