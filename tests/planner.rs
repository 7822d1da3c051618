//! The real planner, simulator and autopilot bridge, with fusion swapped for a test double
//! that publishes the simulator's true target as a confirmed track: whatever the planner does
//! here is its own decision, not a perception error. Authorized, it must still refuse (and
//! release nothing) when the impact would fall outside the geofence, and when the track goes
//! stale just before the release.

use std::time::{Duration, Instant};

use crate::common::*;
use ed25519_dalek::SigningKey;
use trackdrop_authorization::sign_authorization;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, Name, PayloadPhase, PlannerState, RefusalReason, ReleaseCommand, Track, TrackStatus,
    Tracks,
};
use trackdrop_runtime::{unix_ms, Clock, MonotonicClock, Outbox, SharedCounters};

const TRACK: u32 = 1;

/// What the planner said and did in one run.
#[derive(Default)]
struct Seen {
    refusals: Vec<RefusalReason>,
    releases: Vec<ReleaseCommand>,
    payload_left: bool,
}

/// Runs the engagement with the truth-fed track double, authorized from the first plan on, until
/// the planner gives `expected` as its reason (and 2 s more, in which nothing may be released)
/// or 40 s pass; `geofence` is the planner's fence, and `stop_tracks_at_s` the time to release
/// below which the double stops publishing.
fn engage(
    name: &str,
    geofence: &str,
    stop_tracks_at_s: Option<f64>,
    expected: RefusalReason,
) -> Seen {
    let _serial = serial();
    let vehicle = unique_vehicle(name);
    let dir = tempfile::tempdir().unwrap();
    let key = SigningKey::from_bytes(&[7u8; 32]);
    let (sim, bridge) = sim_and_bridge(dir.path(), "");
    let write = |file: &str, text: String| {
        let path = dir.path().join(file);
        std::fs::write(&path, text).unwrap();
        path
    };
    let planner = write(
        "planner.toml",
        format!(
            "wind_ned_m_s = [0.5, -0.3, 0.0]\ngeofence_ned_m = {geofence}\n[[operators]]\nkey_id = 1\npublic_key_hex = \"{}\"\n",
            hex::encode(key.verifying_key().to_bytes())
        ),
    );
    let bus = IpcBus::open(&vehicle, "double").unwrap();
    let mut plans = bus.subscriber(topics::RELEASE_PLAN).unwrap();
    let mut releases = bus
        .subscriber::<ReleaseCommand>(topics::RELEASE_COMMAND)
        .unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let name = Name::new("fusion").unwrap();
    let mut tracks = Outbox::new(
        bus.publisher(topics::TRACKS).unwrap(),
        name,
        SharedCounters::default(),
    );
    let mut operator = Outbox::new(
        bus.publisher(topics::OPERATOR_COMMAND).unwrap(),
        Name::new("ground").unwrap(),
        SharedCounters::default(),
    );
    let _services = [
        service("trackdrop-planner", &vehicle, Some(&planner)),
        service("trackdrop-autopilot", &vehicle, Some(&bridge)),
        service("trackdrop-sim", &vehicle, Some(&sim)),
    ];

    let mut seen = Seen::default();
    let mut authorized = false;
    let mut publishing = true;
    let mut first_seen_ns = None;
    let start = Instant::now();
    let mut until = start + Duration::from_secs(40);
    while Instant::now() < until {
        while let Some(t) = truth.try_recv().unwrap() {
            seen.payload_left |= t.payload != PayloadPhase::Carried;
            if !publishing {
                continue;
            }
            let stamp = t.header.stamp_ns;
            let first = *first_seen_ns.get_or_insert(stamp);
            let mut message = Tracks {
                primary_id: TRACK,
                has_primary: true,
                ..Default::default()
            };
            let diagonal = |v: f64| [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v];
            message
                .tracks
                .push(Track {
                    id: TRACK,
                    status: TrackStatus::Confirmed,
                    position_ned_m: t.target_ned_m,
                    velocity_ned_m_s: t.target_velocity_ned_m_s,
                    position_cov_m2: diagonal(0.04),
                    velocity_cov_m2_s2: diagonal(0.01),
                    quality: 1.0,
                    hits: 100,
                    first_seen_ns: first,
                    last_update_ns: stamp,
                })
                .unwrap();
            tracks.publish(stamp, message).unwrap();
        }
        while let Some(p) = plans.try_recv().unwrap() {
            if !authorized {
                let expires = unix_ms() + 120_000;
                let signed = sign_authorization(&key, 1, &vehicle, TRACK, 1, expires);
                operator.publish(MonotonicClock.now_ns(), signed).unwrap();
                authorized = true;
            }
            // A young track is refused as stale too: in the stale case only what follows the
            // silence counts.
            let counting = publishing == stop_tracks_at_s.is_none();
            if p.refusal != RefusalReason::None && counting {
                if p.refusal == expected && !seen.refusals.contains(&expected) {
                    until = Instant::now() + Duration::from_secs(2);
                }
                seen.refusals.push(p.refusal);
            }
            let closing = p.state == PlannerState::Armed
                && stop_tracks_at_s.is_some_and(|at| p.time_to_release_s < at);
            if authorized && closing && publishing {
                publishing = false;
            }
        }
        while let Some(r) = releases.try_recv().unwrap() {
            seen.releases.push(r);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(authorized, "the planner published no plan");
    if stop_tracks_at_s.is_some() {
        assert!(!publishing, "the planner never armed on the line");
    }
    seen
}

#[test]
fn an_authorized_release_whose_impact_falls_outside_the_geofence_is_refused() {
    // The fence ends 10 m north of the target's start; the release line lies beyond it.
    let fence = "[[-100.0, -60.0], [10.0, -60.0], [10.0, 60.0], [-100.0, 60.0]]";
    let seen = engage("fence", fence, None, RefusalReason::ImpactOutsideGeofence);
    assert!(
        seen.refusals
            .contains(&RefusalReason::ImpactOutsideGeofence),
        "{:?}",
        seen.refusals
    );
    assert!(seen.releases.is_empty(), "{:?}", seen.releases);
    assert!(!seen.payload_left, "the payload left the hook");
}

#[test]
fn a_track_that_goes_stale_just_before_the_release_is_refused() {
    let fence = "[[-100.0, -60.0], [200.0, -60.0], [200.0, 60.0], [-100.0, 60.0]]";
    let seen = engage("stale", fence, Some(1.0), RefusalReason::TrackStale);
    assert!(
        seen.refusals.contains(&RefusalReason::TrackStale),
        "{:?}",
        seen.refusals
    );
    assert!(seen.releases.is_empty(), "{:?}", seen.releases);
    assert!(!seen.payload_left, "the payload left the hook");
}
