//! The perception half of the pipeline as separate processes on the real bus: the simulator
//! (camera, ArduCopter over MAVLink), the autopilot bridge, the detector, the geolocator and
//! fusion. The fused track must find the simulated target from rendered pixels alone, and the
//! test compares it with the simulator's truth, which no pipeline service reads.

use std::time::{Duration, Instant};

use crate::common::*;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_geometry::frames::base_from_cam;
use trackdrop_geometry::GimbalJoints;
use trackdrop_messages::{topics, SimTruth, TrackStatus, Tracks};

struct Outcome {
    confirmed_after: Duration,
    /// Per confirmed sample: position error (m), velocity error (m/s), camera axis off the
    /// target (rad).
    errors: Vec<(f64, f64, f64)>,
}

/// Runs the simulator and the perception services (and the gimbal service if `with_gimbal`),
/// and samples the primary track against the truth for up to 25 s.
fn run_pipeline(name: &str, with_gimbal: bool) -> Outcome {
    let vehicle = unique_vehicle(name);
    let dir = tempfile::tempdir().unwrap();
    let (sim_config, bridge_config) = sim_and_bridge(dir.path(), "");

    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut tracks = bus.subscriber(topics::TRACKS).unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let _fusion = service("trackdrop-fusion", &vehicle, None);
    let _geolocator = service("trackdrop-geolocator", &vehicle, None);
    let _detector = service("trackdrop-detector", &vehicle, None);
    let _gimbal = with_gimbal.then(|| service("trackdrop-gimbal", &vehicle, None));
    let _bridge = service("trackdrop-autopilot", &vehicle, Some(&bridge_config));
    let _sim = service("trackdrop-sim", &vehicle, Some(&sim_config));

    let mut truths: Vec<SimTruth> = Vec::new();
    let mut errors = Vec::new();
    let mut confirmed_after = None;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(25) && errors.len() < 60 {
        while let Some(t) = truth.try_recv().unwrap() {
            truths.push(t);
        }
        let mut latest: Option<Tracks> = None;
        while let Some(t) = tracks.try_recv().unwrap() {
            latest = Some(t);
        }
        if let Some(primary) = latest.as_ref().and_then(|t| t.primary().copied()) {
            if primary.status == TrackStatus::Confirmed {
                confirmed_after.get_or_insert(start.elapsed());
                // The truth at the track's last update.
                if let Some(t) = truths
                    .iter()
                    .min_by_key(|t| t.header.stamp_ns.abs_diff(primary.last_update_ns))
                {
                    let d = |i: usize| primary.position_ned_m[i] - t.target_ned_m[i];
                    let dv = |i: usize| primary.velocity_ned_m_s[i] - t.target_velocity_ned_m_s[i];
                    let [w, x, y, z] = t.uav_ned_from_body_wxyz;
                    let body = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
                    let joints = GimbalJoints {
                        yaw_rad: t.gimbal_yaw_rad,
                        tilt_rad: t.gimbal_tilt_rad,
                    };
                    let axis = body * (base_from_cam(joints) * Vector3::z());
                    let los = Vector3::from(t.target_ned_m) - Vector3::from(t.uav_position_ned_m);
                    errors.push((
                        (d(0).powi(2) + d(1).powi(2)).sqrt(),
                        (dv(0).powi(2) + dv(1).powi(2)).sqrt(),
                        axis.angle(&los),
                    ));
                }
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Outcome {
        confirmed_after: confirmed_after.expect("a confirmed primary track"),
        errors,
    }
}

/// The worst of the last ten samples (about a second, settled).
fn settled(outcome: &Outcome) -> (f64, f64, f64) {
    assert!(
        outcome.errors.len() >= 30,
        "{} confirmed samples in 25 s",
        outcome.errors.len()
    );
    outcome.errors[outcome.errors.len() - 10..]
        .iter()
        .fold((0.0f64, 0.0f64, 0.0f64), |w, e| {
            (w.0.max(e.0), w.1.max(e.1), w.2.max(e.2))
        })
}

#[test]
fn rendered_pixels_become_a_confirmed_track_on_the_true_target() {
    let _serial = serial();
    // The simulator's look-at script points the camera.
    let outcome = run_pipeline("perception", false);
    let (position, velocity, _) = settled(&outcome);
    println!(
        "confirmed after {:?}; settled position error {position:.2} m, velocity error {velocity:.2} m/s",
        outcome.confirmed_after
    );
    // GPS bias 0.3 m, baro bias 0.5 m seen at a slant, a 1 px centroid: about a metre at most.
    assert!(position < 1.5, "position off the truth by {position} m");
    assert!(velocity < 0.8, "velocity off the truth by {velocity} m/s");
}

#[test]
fn the_gimbal_service_finds_the_target_by_searching_and_keeps_the_camera_on_it() {
    let _serial = serial();
    // The gimbal service drives the gimbal from the start: search, then track, in a closed
    // loop through the camera, the detector, the geolocator, fusion and the bridge.
    let outcome = run_pipeline("locked", true);
    let (position, velocity, pointing) = settled(&outcome);
    println!(
        "confirmed after {:?}; settled position error {position:.2} m, velocity error {velocity:.2} m/s, camera axis {:.2} deg off",
        outcome.confirmed_after,
        pointing.to_degrees()
    );
    assert!(position < 1.5, "position off the truth by {position} m");
    assert!(
        pointing < 3f64.to_radians(),
        "camera axis {} deg off the target",
        pointing.to_degrees()
    );
}
