//! The real geolocator and fusion as processes, with the detector and the autopilot bridge
//! swapped for the test: it publishes a hovering UAV's state, a gimbal looking straight down,
//! and the pixels where an ideal pinhole sees a target moving north at 2 m/s. The ground points
//! must be the target's (by the pinhole's closed form, not the geometry crate) and the fused
//! track must lock on its position and velocity.

use std::time::{Duration, Instant};

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, BoundedVec, Detection, Detections, GimbalState, Name, Observation, TrackStatus, Tracks,
    UavState,
};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

const HEIGHT_M: f64 = 40.0;
/// The geolocator's default camera: an ideal pinhole, 640 x 480, f = 500 px.
const FOCAL_PX: f64 = 500.0;

fn target_at(t_s: f64) -> [f64; 2] {
    [-5.0 + 2.0 * t_s, 2.0]
}

/// Straight down with the gimbal at rest: image right is east, image up is north.
fn pixel_of([north, east]: [f64; 2]) -> [f32; 2] {
    [
        (320.0 + FOCAL_PX * east / HEIGHT_M) as f32,
        (240.0 - FOCAL_PX * north / HEIGHT_M) as f32,
    ]
}

#[test]
fn known_pixels_become_the_targets_ground_points_and_a_locked_track() {
    let _serial = serial();
    let vehicle = unique_vehicle("chain");
    let bus = IpcBus::open(&vehicle, "doubles").unwrap();
    let counters = SharedCounters::default;
    let mut uav = Outbox::new(
        bus.publisher(topics::UAV_STATE).unwrap(),
        Name::new("autopilot").unwrap(),
        counters(),
    );
    let mut gimbal = Outbox::new(
        bus.publisher(topics::GIMBAL_STATE).unwrap(),
        Name::new("autopilot").unwrap(),
        counters(),
    );
    let mut detections = Outbox::new(
        bus.publisher(topics::DETECTIONS).unwrap(),
        Name::new("detector").unwrap(),
        counters(),
    );
    let mut observations = bus.subscriber(topics::OBSERVATIONS).unwrap();
    let mut tracks = bus.subscriber(topics::TRACKS).unwrap();
    let _geolocator = service("trackdrop-geolocator", &vehicle, None);
    let _fusion = service("trackdrop-fusion", &vehicle, None);

    let clock = MonotonicClock;
    let start = Instant::now();
    let t0 = clock.now_ns();
    let seconds = |ns: u64| ns.saturating_sub(t0) as f64 * 1e-9;
    let mut next_frame = start;
    let mut point_errors = Vec::new();
    let mut latest: Option<Tracks> = None;
    while start.elapsed() < Duration::from_secs(6) {
        let now = clock.now_ns();
        let state = UavState {
            position_ned_m: [0.0, 0.0, -HEIGHT_M],
            latitude_deg: 47.0,
            longitude_deg: 8.0,
            altitude_amsl_m: 500.0,
            height_above_ground_m: HEIGHT_M,
            ned_from_body_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        uav.publish(now, state).unwrap();
        gimbal.publish(now, GimbalState::default()).unwrap();
        if Instant::now() >= next_frame {
            // Exposed 30 ms ago, as a camera's frame arrives.
            let capture = now - 30_000_000;
            let mut boxes = BoundedVec::default();
            boxes
                .push(Detection {
                    centre_px: pixel_of(target_at(seconds(capture))),
                    confidence: 0.9,
                    ..Default::default()
                })
                .unwrap();
            let frame = Detections {
                detections: boxes,
                image_width_px: 640,
                image_height_px: 480,
                ..Default::default()
            };
            detections.publish(capture, frame).unwrap();
            next_frame += Duration::from_millis(66);
        }
        while let Some(o) = observations.try_recv().unwrap() {
            let o: Observation = o;
            let [n, e] = target_at(seconds(o.header.stamp_ns));
            let d = (o.point_ned_m[0] - n).hypot(o.point_ned_m[1] - e);
            point_errors.push(d);
        }
        while let Some(t) = tracks.try_recv().unwrap() {
            latest = Some(t);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        point_errors.len() > 60,
        "{} observations",
        point_errors.len()
    );
    let worst = point_errors.iter().copied().fold(0.0, f64::max);
    // Pixels are f32: a few millimetres at 40 m.
    assert!(worst < 0.01, "ground points off by up to {worst} m");

    let tracks = latest.expect("tracks");
    let track = tracks.primary().expect("a primary track");
    assert_eq!(track.status, TrackStatus::Confirmed);
    let [n, e] = target_at(seconds(track.last_update_ns));
    let dp = (track.position_ned_m[0] - n).hypot(track.position_ned_m[1] - e);
    let dv = (track.velocity_ned_m_s[0] - 2.0).hypot(track.velocity_ned_m_s[1]);
    assert!(
        dp < 0.3,
        "track {:?} vs ({n}, {e}): {dp} m",
        track.position_ned_m
    );
    assert!(
        dv < 0.2,
        "velocity {:?}: off by {dv} m/s",
        track.velocity_ned_m_s
    );
}
