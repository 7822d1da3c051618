//! Hostile input across the services, in one process on the in-process bus: the real
//! geolocator, fusion, gimbal and planner `run` functions, and the test feeding each input a
//! broken sensor, a confused peer or an attacker would. Every one must be counted (rejected or
//! stale, in the service's heartbeat), nothing may be released, and every service must still
//! be running at the end and stop cleanly. The matrix is printed (docs/reliability.md).

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::common::{wait_for, wait_running, GIVE_UP};
use trackdrop_authorization::{sign, OperatorKey};
use trackdrop_bus::in_process::{InProcessBus, InProcessNode};
use trackdrop_bus::{Publisher, Subscriber, Transport};
use trackdrop_messages::{
    topics, BoundedVec, Counters, Detection, Detections, GimbalState, Header, Message, Name,
    Observation, OperatorAction, OperatorCommand, PlatformFeatures, Topic, Track, TrackStatus,
    Tracks, UavState,
};
use trackdrop_runtime::{Clock, MonotonicClock, ServiceNode, StopFlag};

const VEHICLE: &str = "hostile";

fn now() -> u64 {
    MonotonicClock.now_ns()
}

fn header(stamp_ns: u64) -> Header {
    Header {
        stamp_ns,
        source: Name::new("test").unwrap(),
        ..Default::default()
    }
}

fn level_state(stamp_ns: u64) -> UavState {
    UavState {
        header: header(stamp_ns),
        position_ned_m: [0.0, 0.0, -20.0],
        ned_from_body_wxyz: [1.0, 0.0, 0.0, 0.0],
        latitude_deg: 47.0,
        longitude_deg: 8.0,
        altitude_amsl_m: 500.0,
        height_above_ground_m: 20.0,
        ..Default::default()
    }
}

fn detections(stamp_ns: u64, centres: &[[f32; 2]]) -> Detections {
    let mut boxes = BoundedVec::default();
    for c in centres {
        let _ = boxes.push(Detection {
            centre_px: *c,
            confidence: 0.9,
            ..Default::default()
        });
    }
    Detections {
        header: header(stamp_ns),
        detections: boxes,
        image_width_px: 640,
        image_height_px: 480,
        ..Default::default()
    }
}

fn observation(stamp_ns: u64, point: [f64; 3]) -> Observation {
    Observation {
        header: header(stamp_ns),
        point_ned_m: point,
        camera_ned_m: [0.0, 0.0, -20.0],
        features: PlatformFeatures {
            height_m: 20.0,
            los_elevation_rad: 1.2,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// The last counters each service reported, read from the heartbeats.
struct Beats {
    subscriber: <InProcessNode as Transport>::Subscriber<trackdrop_messages::Heartbeat>,
    latest: std::collections::HashMap<String, Counters>,
}

impl Beats {
    fn counters(&mut self, service: &str) -> Counters {
        while let Some(b) = self.subscriber.try_recv().unwrap() {
            self.latest
                .insert(b.header.source.as_str().to_owned(), b.counters);
        }
        self.latest.get(service).copied().unwrap_or_default()
    }

    /// Waits for `service`'s rejected + stale count to grow past `before`; returns the growth.
    fn grown(&mut self, service: &str, before: Counters) -> (u64, u64) {
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            let c = self.counters(service);
            let grown = (c.rejected - before.rejected, c.stale - before.stale);
            if grown != (0, 0) || Instant::now() > deadline {
                return grown;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn publisher<M: Message>(node: &InProcessNode, topic: Topic<M>) -> impl FnMut(M) {
    let mut p = node.publisher(topic).unwrap();
    move |m: M| p.send(&m).unwrap()
}

#[test]
fn hostile_inputs_are_counted_nothing_is_released_and_every_service_stays_up() {
    let bus = InProcessBus::new();
    let stop = StopFlag::new();
    let test = bus.node(VEHICLE);
    let mut beats = Beats {
        subscriber: test.subscriber(topics::HEARTBEAT).unwrap(),
        latest: Default::default(),
    };
    let mut releases = test.subscriber(topics::RELEASE_COMMAND).unwrap();
    let mut observations = test.subscriber(topics::OBSERVATIONS).unwrap();
    let mut uav = publisher(&test, topics::UAV_STATE);
    let mut gimbal = publisher(&test, topics::GIMBAL_STATE);
    let mut frames = publisher(&test, topics::DETECTIONS);
    let mut geolocated = publisher(&test, topics::OBSERVATIONS);
    let mut tracks = publisher(&test, topics::TRACKS);
    let mut operator = publisher(&test, topics::OPERATOR_COMMAND);
    let key = ed25519_dalek::SigningKey::from_bytes(&[9u8; 32]);
    let planner_config = trackdrop_planner::PlannerServiceConfig {
        operators: vec![OperatorKey::of(1, &key)],
        ..Default::default()
    };
    let node = |name: &str| {
        ServiceNode::new(
            bus.node(VEHICLE),
            Arc::new(MonotonicClock),
            VEHICLE,
            name,
            stop.clone(),
        )
        .unwrap()
    };
    let (mut g, mut f, mut p, mut gb) = (
        node("geolocator"),
        node("fusion"),
        node("planner"),
        node("gimbal"),
    );
    let mut matrix: Vec<(&str, &str, (u64, u64))> = Vec::new();

    std::thread::scope(|scope| {
        let services = [
            scope.spawn(|| trackdrop_geolocator::run(&mut g, &Default::default())),
            scope.spawn(|| trackdrop_fusion_service::run(&mut f, &Default::default())),
            scope.spawn(|| trackdrop_planner::run(&mut p, &planner_config)),
            scope.spawn(|| trackdrop_gimbal::run(&mut gb, &Default::default())),
        ];
        assert!(
            wait_running(
                &mut beats.subscriber,
                &["geolocator", "fusion", "planner", "gimbal"],
                Duration::from_secs(20)
            ),
            "the four services running"
        );
        // Good states first, so that what follows is judged against a working pipeline.
        for k in 0..10 {
            uav(level_state(now() - (10 - k) * 10_000_000));
            gimbal(GimbalState {
                header: header(now() - (10 - k) * 10_000_000),
                ..Default::default()
            });
        }
        let mut case = |input: &'static str, service: &'static str, feed: &mut dyn FnMut()| {
            let before = beats.counters(service);
            feed();
            matrix.push((input, service, beats.grown(service, before)));
        };
        case("UAV state with a NaN position", "geolocator", &mut || {
            uav(UavState {
                position_ned_m: [f64::NAN, 0.0, -20.0],
                ..level_state(now())
            })
        });
        case(
            "UAV state with a zero quaternion",
            "geolocator",
            &mut || {
                uav(UavState {
                    ned_from_body_wxyz: [0.0; 4],
                    ..level_state(now())
                })
            },
        );
        case("UAV state stamped a day ahead", "geolocator", &mut || {
            uav(level_state(now() + 86_400_000_000_000))
        });
        case("UAV state older than the last", "geolocator", &mut || {
            uav(level_state(now() - 5_000_000_000))
        });
        case(
            "gimbal state with an infinite tilt",
            "geolocator",
            &mut || {
                gimbal(GimbalState {
                    header: header(now()),
                    tilt_rad: f64::INFINITY,
                    ..Default::default()
                })
            },
        );
        case("detection with a NaN centre", "geolocator", &mut || {
            let t = now();
            uav(level_state(t));
            gimbal(GimbalState {
                header: header(t),
                ..Default::default()
            });
            frames(detections(t - 5_000_000, &[[f32::NAN, 240.0]]));
            uav(level_state(t + 10_000_000));
            gimbal(GimbalState {
                header: header(t + 10_000_000),
                ..Default::default()
            });
        });
        case(
            "frame older than the state history",
            "geolocator",
            &mut || frames(detections(now() - 60_000_000_000, &[[320.0, 240.0]])),
        );
        case("observation with a NaN point", "fusion", &mut || {
            geolocated(observation(now(), [f64::NAN, 0.0, 0.0]))
        });
        case(
            "observation older than its track's last",
            "fusion",
            &mut || {
                let t = now();
                geolocated(observation(t, [1.0, 1.0, 0.0]));
                geolocated(observation(t - 2_000_000_000, [1.0, 1.0, 0.0]));
            },
        );
        let signed = |nonce: u64, expires_unix_ms: u64, key: &ed25519_dalek::SigningKey| {
            sign(
                key,
                1,
                VEHICLE,
                OperatorCommand {
                    action: OperatorAction::Authorize,
                    target_track_id: 1,
                    nonce,
                    expires_unix_ms,
                    ..Default::default()
                },
            )
        };
        let unix_ms = trackdrop_runtime::unix_ms();
        let forger = ed25519_dalek::SigningKey::from_bytes(&[66u8; 32]);
        case(
            "authorization signed by an unknown key",
            "planner",
            &mut || operator(signed(1, unix_ms + 60_000, &forger)),
        );
        case("authorization without a signature", "planner", &mut || {
            operator(OperatorCommand {
                header: header(now()),
                action: OperatorAction::Authorize,
                target_track_id: 1,
                nonce: 2,
                expires_unix_ms: unix_ms + 60_000,
                ..Default::default()
            })
        });
        case("authorization already expired", "planner", &mut || {
            operator(signed(3, unix_ms - 1_000, &key))
        });
        let valid = signed(4, unix_ms + 60_000, &key);
        // The planner takes commands in order: the copy comes after the original was used.
        operator(valid);
        case("the same authorization replayed", "planner", &mut || {
            operator(valid)
        });
        // Sixteen targets a frame: more candidates than the tracker holds (8).
        case(
            "a flood of 16 detections a frame at 100 Hz",
            "fusion",
            &mut || {
                let centres: Vec<[f32; 2]> =
                    (0..16).map(|i| [20.0 + 37.0 * i as f32, 400.0]).collect();
                for _ in 0..100 {
                    let t = now();
                    uav(level_state(t));
                    gimbal(GimbalState {
                        header: header(t),
                        ..Default::default()
                    });
                    frames(detections(t - 2_000_000, &centres));
                    std::thread::sleep(Duration::from_millis(10));
                }
            },
        );
        // A confirmed track with a NaN velocity: the gimbal and the planner must not act on it.
        let mut t = Tracks {
            header: header(now()),
            primary_id: 9,
            has_primary: true,
            ..Default::default()
        };
        t.tracks
            .push(Track {
                id: 9,
                status: TrackStatus::Confirmed,
                position_ned_m: [5.0, 0.0, 0.0],
                velocity_ned_m_s: [f64::NAN, 0.0, 0.0],
                last_update_ns: now(),
                ..Default::default()
            })
            .unwrap();
        for _ in 0..20 {
            tracks(t);
            std::thread::sleep(Duration::from_millis(10));
        }

        let located = wait_for(GIVE_UP, || observations.try_recv().unwrap());
        assert!(
            located.is_some(),
            "the geolocator went quiet after the hostile inputs"
        );
        assert!(
            releases.try_recv().unwrap().is_none(),
            "something was released"
        );
        for s in &services {
            assert!(!s.is_finished(), "a service stopped on hostile input");
        }
        stop.request();
        for s in services {
            s.join().unwrap().expect("a clean stop");
        }
    });

    println!("| input | service | rejected | stale |");
    println!("|---|---|---:|---:|");
    for (input, service, (rejected, stale)) in &matrix {
        println!("| {input} | {service} | {rejected} | {stale} |");
    }
    for (input, service, (rejected, stale)) in &matrix {
        assert!(rejected + stale > 0, "{service} did not count: {input}");
    }
}
