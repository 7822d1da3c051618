//! The perception half of the pipeline as separate processes on the real bus: the simulator
//! (camera, ArduCopter over MAVLink), the autopilot bridge, the detector, the geolocator and
//! fusion. The fused track must find the simulated target from rendered pixels alone, and the
//! test compares it with the simulator's truth, which no pipeline service reads.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, SimTruth, TrackStatus, Tracks};

fn service(binary: &str, vehicle: &str, config: Option<&Path>) -> Running {
    let mut command = Command::new(bin(binary));
    command.args(["--vehicle", vehicle]);
    if let Some(config) = config {
        command.arg("--config").arg(config);
    }
    Running::spawn(&mut command)
}

#[test]
fn rendered_pixels_become_a_confirmed_track_on_the_true_target() {
    let _serial = serial();
    let vehicle = unique_vehicle("pipeline");
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let scenario = format!(
        "{}/deploy/scenarios/drop-20m.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let sim_config = dir.path().join("sim.toml");
    std::fs::write(
        &sim_config,
        format!("scenario = \"{scenario}\"\ntcp_listen = \"127.0.0.1:{port}\"\nudp_send = \"\"\n"),
    )
    .unwrap();
    let bridge_config = dir.path().join("autopilot.toml");
    std::fs::write(
        &bridge_config,
        format!("connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.2\n"),
    )
    .unwrap();

    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut tracks = bus.subscriber(topics::TRACKS).unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let _fusion = service("trackdrop-fusion", &vehicle, None);
    let _geolocator = service("trackdrop-geolocator", &vehicle, None);
    let _detector = service("trackdrop-detector", &vehicle, None);
    let _bridge = service("trackdrop-autopilot", &vehicle, Some(&bridge_config));
    let _sim = service("trackdrop-sim", &vehicle, Some(&sim_config));

    let mut truths: Vec<SimTruth> = Vec::new();
    let mut errors = Vec::new();
    let mut confirmed_at = None;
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
                confirmed_at.get_or_insert(start.elapsed());
                // The truth at the track's last update.
                if let Some(t) = truths
                    .iter()
                    .min_by_key(|t| t.header.stamp_ns.abs_diff(primary.last_update_ns))
                {
                    let d = |i: usize| primary.position_ned_m[i] - t.target_ned_m[i];
                    let dv = |i: usize| primary.velocity_ned_m_s[i] - t.target_velocity_ned_m_s[i];
                    errors.push((
                        (d(0).powi(2) + d(1).powi(2)).sqrt(),
                        (dv(0).powi(2) + dv(1).powi(2)).sqrt(),
                    ));
                }
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let confirmed_at = confirmed_at.expect("a confirmed primary track");
    assert!(
        errors.len() >= 30,
        "{} confirmed samples in 25 s",
        errors.len()
    );
    // Settled: the last second or so of samples.
    let settled = &errors[errors.len() - 10..];
    let worst = settled
        .iter()
        .fold((0.0f64, 0.0f64), |w, e| (w.0.max(e.0), w.1.max(e.1)));
    println!("confirmed after {confirmed_at:?}; settled position error {:.2} m, velocity error {:.2} m/s", worst.0, worst.1);
    // GPS bias 0.3 m, baro bias 0.5 m seen at a slant, a 1 px centroid: about a metre at most.
    assert!(worst.0 < 1.5, "position off the truth by {} m", worst.0);
    assert!(worst.1 < 0.8, "velocity off the truth by {} m/s", worst.1);
}
