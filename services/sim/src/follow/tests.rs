use mavlink::dialects::ardupilotmega::{
    MavCmd, MavResult, MavType, COMMAND_ACK_DATA, LOCAL_POSITION_NED_DATA,
};
use trackdrop_mavlink::tlog::{self, TlogRecord};

use nalgebra::Vector3;
use trackdrop_mavlink::units::{deg_from_deg_e7, m_from_mm};

use super::gripper::GripperOutput;
use super::*;

const TLOG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/ardupilot/arducopter-4.7-servo-gimbal-gripper.tlog"
);

/// The recording's gripper: SERVO8, grab 2000 us, release 1000 us (`parameters.parm`).
fn recorded_gripper() -> GripperOutput {
    GripperOutput {
        channel: 8,
        grab_pwm: 2000,
        release_pwm: 1000,
    }
}

fn records() -> Vec<TlogRecord> {
    tlog::read(&std::fs::read(TLOG).expect("the recorded tlog")).expect("a readable tlog")
}

struct Replay {
    follower: Follower,
    events: Vec<(u64, Event)>,
    sent: Vec<MavMessage>,
}

/// The recorded ArduCopter through the follower, polled after every message on the
/// recording's own arrival times.
fn replay(gripper: GripperOutput) -> Replay {
    let records = records();
    let start = records[0].arrival_ns;
    let config = ExternalConfig {
        gripper,
        ..ExternalConfig::default()
    };
    let mut follower = Follower::new(config, start);
    let mut events = Vec::new();
    let mut sent = Vec::new();
    for r in &records {
        for e in follower.handle(r.arrival_ns, r.header, &r.message) {
            events.push((r.arrival_ns, e));
        }
        for e in follower.poll(r.arrival_ns, |m| {
            sent.push(m.clone());
            true
        }) {
            events.push((r.arrival_ns, e));
        }
    }
    Replay {
        follower,
        events,
        sent,
    }
}

#[test]
fn the_recorded_arducopter_is_followed_on_its_physics_from_its_ekf_origin() {
    let replay = replay(recorded_gripper());
    let origin = replay
        .events
        .iter()
        .find_map(|(_, e)| match e {
            Event::Origin(o) => Some(*o),
            _ => None,
        })
        .expect("the EKF origin");
    // SITL's --home of the recording, and its GPS altitude there (home + 0.1 m).
    assert!(
        (origin.latitude_deg - -35.363261).abs() < 1e-5,
        "{origin:?}"
    );
    assert!(
        (origin.longitude_deg - 149.165230).abs() < 1e-5,
        "{origin:?}"
    );
    assert!((origin.altitude_m - 584.1).abs() < 0.5, "{origin:?}");
    assert_eq!(replay.follower.truth_source(), TruthSource::Physics);
    // SIM_STATE came from the start, long before the origin (35 s): the estimate never stood in.
    assert!(
        !replay
            .events
            .iter()
            .any(|(_, e)| matches!(e, Event::Notice(n) if n.contains("stands in"))),
        "{:?}",
        replay.events
    );
    // The world asked for its truth first, and read the simulator's parameters.
    let first_interval = replay.sent.iter().find_map(|m| match m {
        MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
            Some(c.param1)
        }
        _ => None,
    });
    assert_eq!(first_interval, Some(f32::from(SIM_STATE_DATA::ID as u16)));
    assert!(replay
        .sent
        .iter()
        .any(|m| matches!(m, MavMessage::PARAM_REQUEST_READ(r) if r.param_id.to_str() == Ok("SIM_WIND_SPD"))));
}

/// The physics' truth and the EKF's estimate of one instant agree as closely as a good EKF
/// does, and only if SIM_STATE's quaternion, its position's units and the origin are read
/// right. Each SIM_STATE is paired here by hand with its burst's ATTITUDE and
/// LOCAL_POSITION_NED (the same `time_boot_ms`, just before it in the recording).
#[test]
fn the_truth_of_each_burst_agrees_with_the_estimate_of_that_instant() {
    let records = records();
    let origin = records
        .iter()
        .find_map(|r| match &r.message {
            MavMessage::GPS_GLOBAL_ORIGIN(o) => Some(Home(Wgs84 {
                latitude_deg: deg_from_deg_e7(o.latitude),
                longitude_deg: deg_from_deg_e7(o.longitude),
                altitude_m: m_from_mm(o.altitude),
            })),
            _ => None,
        })
        .expect("the EKF origin");
    let (mut attitude, mut local): (Option<ATTITUDE_DATA>, Option<LOCAL_POSITION_NED_DATA>) =
        (None, None);
    let mut compared = 0;
    let (mut worst_position, mut worst_angle) = (0.0f64, 0.0f64);
    for r in &records {
        match &r.message {
            MavMessage::ATTITUDE(a) => attitude = Some(a.clone()),
            MavMessage::LOCAL_POSITION_NED(p) => local = Some(p.clone()),
            MavMessage::SIM_STATE(s) => {
                let (Some(a), Some(p)) = (&attitude, &local) else {
                    continue;
                };
                if a.time_boot_ms != p.time_boot_ms {
                    continue;
                }
                let truth = physics_state(s, &origin, 0).expect("a good SIM_STATE");
                let estimate = Vector3::new(p.x, p.y, p.z).cast::<f64>();
                worst_position = worst_position.max((truth.position_ned_m - estimate).norm());
                let estimated = UnitQuaternion::from_euler_angles(
                    f64::from(a.roll),
                    f64::from(a.pitch),
                    f64::from(a.yaw),
                );
                worst_angle = worst_angle.max(estimated.angle_to(&truth.ned_from_body));
                compared += 1;
            }
            _ => {}
        }
    }
    assert!(compared > 100, "only {compared} instants compared");
    assert!(worst_position < 1.0, "position off by {worst_position} m");
    assert!(
        worst_angle.to_degrees() < 3.0,
        "attitude off by {} deg",
        worst_angle.to_degrees()
    );
}

/// Each SIM_STATE takes its burst's time: that of the messages with a boot time just before
/// it, not its own arrival.
#[test]
fn each_truth_takes_the_time_of_its_burst() {
    let records = records();
    let mut follower = Follower::new(ExternalConfig::default(), records[0].arrival_ns);
    let mut paired = 0;
    for r in &records {
        let before = follower.track().latest_state().map(|s| s.t_ns);
        follower.handle(r.arrival_ns, r.header, &r.message);
        let after = follower.track().latest_state().map(|s| s.t_ns);
        if let (MavMessage::SIM_STATE(_), Some(t)) = (&r.message, after) {
            if before == after {
                continue;
            }
            // Its burst's stamp: before it arrived, by the burst's spread and the link's delay.
            assert!(
                t < r.arrival_ns && t + 2 * SAME_BURST_NS > r.arrival_ns,
                "a truth stamped {t} arrived at {}",
                r.arrival_ns
            );
            paired += 1;
        }
    }
    assert!(paired > 100, "{paired}");
}

#[test]
fn the_payload_falls_from_the_state_at_the_gripper_servos_instant() {
    let records = records();
    // The servo report where SERVO8 first reaches 1000 us, and the truths around it.
    let opening = records
        .iter()
        .scan(false, |held, r| {
            Some(match &r.message {
                MavMessage::SERVO_OUTPUT_RAW(s) if s.servo8_raw >= 1500 => {
                    *held = true;
                    None
                }
                MavMessage::SERVO_OUTPUT_RAW(s) if *held && s.servo8_raw <= 1000 => {
                    Some(s.time_usec)
                }
                _ => None,
            })
        })
        .flatten()
        .next()
        .expect("the recording releases");
    let mut follower = Follower::new(
        ExternalConfig {
            gripper: recorded_gripper(),
            ..ExternalConfig::default()
        },
        records[0].arrival_ns,
    );
    let mut released = Vec::new();
    let mut neighbours = None;
    for r in &records {
        follower.handle(r.arrival_ns, r.header, &r.message);
        for e in follower.poll(r.arrival_ns, |_| true) {
            if let Event::Released(state) = e {
                released.push(state);
            }
        }
        // A little after the release, the states around it are all in.
        if let Some(state) = released.first() {
            if neighbours.is_none() && r.arrival_ns > state.t_ns + 200_000_000 {
                let track = follower.track();
                neighbours = Some((
                    track.state_at(state.t_ns - 20_000_000).unwrap(),
                    track.state_at(state.t_ns + 20_000_000).unwrap(),
                ));
            }
        }
    }
    assert_eq!(released.len(), 1, "one payload: {released:?}");
    let state = released[0];
    // After the takeoff to 20 m and 4 s north at 3 m/s (the recording's sent commands).
    assert!((-state.position_ned_m.z - 20.0).abs() < 2.0, "{state:?}");
    assert!(state.velocity_ned_m_s.norm() < 4.0, "{state:?}");
    // Its instant is the servo report's, on the follower's clock: the ATTITUDE of the same
    // millisecond arrives just after it.
    let attitude_arrival = records
        .iter()
        .find_map(|r| match &r.message {
            MavMessage::ATTITUDE(a) if a.time_boot_ms >= opening / 1000 => Some(r.arrival_ns),
            _ => None,
        })
        .unwrap();
    assert!(
        state.t_ns <= attitude_arrival && state.t_ns + 30_000_000 > attitude_arrival,
        "released at {} ns, that millisecond's ATTITUDE arrived at {attitude_arrival} ns",
        state.t_ns
    );
    let (before, after) = neighbours.expect("the states around the release");
    let between = (state.position_ned_m - before.position_ned_m).norm()
        + (after.position_ned_m - state.position_ned_m).norm();
    assert!(
        between <= (after.position_ned_m - before.position_ned_m).norm() + 1e-6,
        "the released state is not on the path between its neighbours"
    );
}

#[test]
fn a_gripper_channel_that_never_moves_or_carries_nothing_is_named() {
    // SERVO5 is the mount's roll servo: it holds 1500 us while the autopilot says "releasing".
    let still = replay(GripperOutput {
        channel: 5,
        ..recorded_gripper()
    });
    let notices: Vec<_> = still
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            Event::Notice(n) => Some(n.as_str()),
            _ => None,
        })
        .collect();
    assert!(
        notices
            .iter()
            .any(|n| n.contains("servo output 5 has not reached 1000 us")),
        "{notices:?}"
    );
    assert!(!still
        .events
        .iter()
        .any(|(_, e)| matches!(e, Event::Released(_))));
    let undriven = replay(GripperOutput {
        channel: 12,
        ..recorded_gripper()
    });
    assert!(undriven.events.iter().any(
        |(_, e)| matches!(e, Event::Notice(n) if n.contains("servo output 12 carries no pulse"))
    ));
}

#[test]
fn without_sim_state_the_estimate_stands_in_with_a_warning() {
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let mut follower = Follower::new(ExternalConfig::default(), 0);
    let at = |ms: u64| ms * 1_000_000;
    follower.handle(
        at(0),
        header,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            ..Default::default()
        }),
    );
    follower.handle(
        at(1),
        header,
        &MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude: -353632610,
            longitude: 1491652300,
            altitude: 584_000,
            ..Default::default()
        }),
    );
    let mut sent = Vec::new();
    follower.poll(at(2), |m| {
        sent.push(m.clone());
        true
    });
    assert!(sent.iter().any(|m| matches!(m,
        MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && c.param1 == 108.0)));
    // The bridge's answer on a shared port is not the world's.
    follower.handle(
        at(3),
        header,
        &MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            result: MavResult::MAV_RESULT_DENIED,
            target_component: 191,
            ..Default::default()
        }),
    );
    follower.poll(at(3), |_| true);
    assert_eq!(follower.truth_source(), TruthSource::Waiting);
    // An autopilot without the message in its map denies it.
    follower.handle(
        at(3),
        header,
        &MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            result: MavResult::MAV_RESULT_DENIED,
            ..Default::default()
        }),
    );
    let events = follower.poll(at(4), |_| true);
    assert_eq!(follower.truth_source(), TruthSource::Estimate);
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::Notice(n) if n.contains("stands in for the truth"))));
    for ms in [10u32, 30] {
        follower.handle(
            at(u64::from(ms)),
            header,
            &MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: 5.0,
                y: -2.0,
                z: -20.0,
                vx: 1.0,
                ..Default::default()
            }),
        );
        follower.handle(
            at(u64::from(ms)),
            header,
            &MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: ms,
                yaw: 0.5,
                ..Default::default()
            }),
        );
    }
    let state = follower.track().latest_state().copied().unwrap();
    assert!((state.position_ned_m - Vector3::new(5.0, -2.0, -20.0)).norm() < 1e-3);
    assert!((state.ned_from_body.euler_angles().2 - 0.5).abs() < 1e-6);
    // The refused SIM_STATE no longer holds the world back: it runs on the estimate.
    assert_eq!(follower.waiting_for(at(40)), None);
}

#[test]
fn silence_on_the_port_points_at_sitls_one_client_per_port() {
    let mut follower = Follower::new(ExternalConfig::default(), 0);
    assert!(follower.poll(4_000_000_000, |_| true).is_empty());
    let events = follower.poll(6_000_000_000, |_| true);
    assert!(
        events
            .iter()
            .any(|e| matches!(e, Event::Notice(n) if n.contains("one client per TCP port"))),
        "{events:?}"
    );
    assert!(follower
        .waiting_for(6_000_000_000)
        .is_some_and(|w| w.contains("another client on its port?")));
}
