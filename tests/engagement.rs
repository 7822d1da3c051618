//! The whole engagement as separate processes on the real bus, the test standing in for the
//! ground station: the simulator, the autopilot bridge, the detector, the geolocator, fusion,
//! the gimbal and the planner. The planner must refuse for want of an authorization (and
//! release nothing); authorized, it releases once (on that pass if there is still time, else
//! on the next), and the payload must land within a metre of the target moving at 2 m/s,
//! from 20 m.

use std::time::{Duration, Instant};

use crate::common::*;
use ed25519_dalek::SigningKey;
use trackdrop_authorization::sign_authorization;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, Name, PayloadPhase, PlannerState, RefusalReason, ReleaseCommand, TrackStatus,
};
use trackdrop_runtime::{Clock, MonotonicClock, Outbox, SharedCounters};

#[test]
fn refused_without_authorization_then_authorized_the_drop_lands_within_a_metre() {
    engage(Layout::Whole(SimMount::RateServo));
}

/// The same engagement with the simulator's gimbal behaving as ArduPilot's servo mount (flags
/// 44 beside body-frame angles, NaN rates, earth-frame pitch rates, its own levelling) and the
/// bridge told nothing of it, as with a real ArduCopter.
#[test]
fn on_an_ardupilot_servo_mount_the_drop_lands_within_a_metre_too() {
    engage(Layout::Whole(SimMount::ArdupilotServo));
}

/// The path of an engagement beside ArduPilot SITL, with the simulator's vehicle half standing
/// in for SITL: the world follows the vehicle's SIM_STATE, its mount's status and its
/// gripper's servo output over a second serial port, renders from that and drops the payload
/// at the servo's instant.
#[test]
fn with_the_world_following_an_external_autopilot_the_drop_lands_within_a_metre() {
    engage(Layout::Split);
}

#[derive(Debug, Clone, Copy)]
enum Layout {
    /// One simulator process: vehicle, autopilot, world and camera.
    Whole(SimMount),
    /// The vehicle and autopilot in one, the world and camera in another.
    Split,
}

fn engage(layout: Layout) {
    let _serial = serial();
    let vehicle = unique_vehicle("engage");
    let dir = tempfile::tempdir().unwrap();
    let key = SigningKey::from_bytes(&[42u8; 32]);
    let (sims, bridge) = match layout {
        Layout::Whole(mount) => {
            let (sim, bridge) = sim_and_bridge_with(dir.path(), mount, "");
            (vec![("sim", sim)], bridge)
        }
        Layout::Split => {
            let (vehicle_half, world_half, bridge) = split_sims_and_bridge(dir.path());
            (
                vec![("vehicle-sim", vehicle_half), ("world", world_half)],
                bridge,
            )
        }
    };
    let write = |name: &str, text: String| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let planner = write(
        "planner.toml",
        format!(
            "wind_ned_m_s = [0.5, -0.3, 0.0]\n[[operators]]\nkey_id = 1\npublic_key_hex = \"{}\"\n",
            hex::encode(key.verifying_key().to_bytes())
        ),
    );
    let bus = IpcBus::open(&vehicle, "ground").unwrap();
    let mut tracks = bus.subscriber(topics::TRACKS).unwrap();
    let mut plans = bus.subscriber(topics::RELEASE_PLAN).unwrap();
    let mut releases = bus
        .subscriber::<ReleaseCommand>(topics::RELEASE_COMMAND)
        .unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let mut operator = Outbox::new(
        bus.publisher(topics::OPERATOR_COMMAND).unwrap(),
        Name::new("ground").unwrap(),
        SharedCounters::default(),
    );
    let mut _services = vec![
        service("trackdrop-fusion", &vehicle, None),
        service("trackdrop-geolocator", &vehicle, None),
        service("trackdrop-detector", &vehicle, None),
        service("trackdrop-gimbal", &vehicle, None),
        service("trackdrop-planner", &vehicle, Some(&planner)),
        service("trackdrop-autopilot", &vehicle, Some(&bridge)),
    ];
    _services.extend(
        sims.iter()
            .map(|(name, sim)| named_service("trackdrop-sim", &vehicle, Some(name), Some(sim))),
    );

    let start = Instant::now();
    let mut refused_unauthorized = false;
    let mut authorized: Option<u32> = None;
    let mut nonce = 0;
    let mut released = Vec::new();
    let mut landed = None;
    while start.elapsed() < Duration::from_secs(60) && landed.is_none() {
        while let Some(p) = plans.try_recv().unwrap() {
            if p.state == PlannerState::Refused && p.refusal == RefusalReason::NotAuthorized {
                refused_unauthorized = true;
            }
        }
        while let Some(r) = releases.try_recv().unwrap() {
            released.push((start.elapsed(), r));
        }
        // Authorize only once the planner has refused a pass for want of it; follow the
        // primary track if the vehicle re-acquires the target as a new one.
        while let Some(t) = tracks.try_recv().unwrap() {
            if let Some(p) = t.primary().filter(|p| p.status == TrackStatus::Confirmed) {
                if refused_unauthorized && authorized != Some(p.id) {
                    assert!(released.is_empty(), "released before any authorization");
                    nonce += 1;
                    operator
                        .publish(
                            MonotonicClock.now_ns(),
                            sign_authorization(
                                &key,
                                1,
                                &vehicle,
                                p.id,
                                nonce,
                                trackdrop_runtime::unix_ms() + 60_000,
                            ),
                        )
                        .unwrap();
                    authorized = Some(p.id);
                }
            }
        }
        while let Some(t) = truth.try_recv().unwrap() {
            if t.payload != PayloadPhase::Carried {
                assert!(
                    authorized.is_some(),
                    "the payload left without an authorization"
                );
            }
            if t.payload == PayloadPhase::Landed {
                landed = Some(t);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        refused_unauthorized,
        "no pass was refused for want of an authorization"
    );
    let landed = landed.expect("the payload landed within 60 s");
    assert_eq!(released.len(), 1, "one release command: {released:?}");
    println!(
        "{layout:?}: released after {:?}, landed {:.2} m from the target",
        released[0].0, landed.miss_m
    );
    assert!(landed.miss_m < 1.0, "missed by {} m", landed.miss_m);
}
