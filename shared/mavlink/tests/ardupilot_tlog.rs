//! A real ArduCopter's traffic as golden input: ArduPilot SITL 4.7.0-dev, servo gimbal
//! (`MNT1_TYPE 1`) and servo gripper, 110 s of ground, takeoff, gimbal rates, guidance and
//! release, recorded with pymavlink (`tests/fixtures/ardupilot/`). Every message goes through
//! the bridge's receive step as it arrived, on the recording's own arrival times.

use std::f64::consts::FRAC_PI_2;

use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage};
use trackdrop_geometry::frames::base_from_cam_rolled;
use trackdrop_geometry::GimbalJoints;
use trackdrop_mavlink::commands::outcome_of;
use trackdrop_mavlink::inbound::{Inbound, Receiver};
use trackdrop_mavlink::outbound::ReleaseMethod;
use trackdrop_mavlink::payload::PayloadTracker;
use trackdrop_mavlink::profile::{Autopilot, Overrides};
use trackdrop_mavlink::state::ned_from_body;
use trackdrop_mavlink::tlog::{self, TlogRecord};
use trackdrop_mavlink::Target;
use trackdrop_messages::{
    CommandOutcome, GimbalState, GpsFix, PayloadState, ReleaseCommand, ReleaseEvidence, UavState,
    VehicleStatus,
};

const TLOG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/ardupilot/arducopter-4.7-servo-gimbal-gripper.tlog"
);

fn records() -> Vec<TlogRecord> {
    tlog::read(&std::fs::read(TLOG).expect("the recorded tlog")).expect("a readable tlog")
}

struct Replay {
    records: Vec<TlogRecord>,
    inbound: Vec<(usize, Inbound)>,
}

/// The recording through the bridge's receive step, configured with nothing: the autopilot
/// and its conventions come from its heartbeat.
fn replay() -> Replay {
    let records = records();
    let target = Target {
        system: 1,
        component: 1,
        gimbal_device_id: 0,
    };
    let mut receiver = Receiver::new(target, Overrides::default());
    let inbound = records
        .iter()
        .enumerate()
        .map(|(i, r)| (i, receiver.receive(&r.header, &r.message, r.arrival_ns)))
        .collect();
    Replay { records, inbound }
}

fn seconds_in(replay: &Replay, i: usize) -> f64 {
    (replay.records[i].arrival_ns - replay.records[0].arrival_ns) as f64 * 1e-9
}

/// ZYX Euler angles written out from the quaternion, independently of nalgebra's.
fn euler(q: [f32; 4]) -> (f64, f64, f64) {
    let [w, x, y, z] = q.map(f64::from);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    (roll, pitch, yaw)
}

fn gimbal_states(replay: &Replay) -> Vec<(usize, GimbalState)> {
    replay
        .inbound
        .iter()
        .filter_map(|(i, inbound)| match inbound {
            Inbound::Gimbal(g) => Some((*i, *g)),
            _ => None,
        })
        .collect()
}

#[test]
fn the_recorded_arducopter_is_recognised_with_its_modes() {
    let replay = replay();
    let beats: Vec<(u32, bool)> = replay
        .inbound
        .iter()
        .filter_map(|(_, inbound)| match inbound {
            Inbound::Heartbeat {
                custom_mode,
                armed,
                autopilot,
            } => {
                assert_eq!(*autopilot, Ok(Autopilot::ArduCopter));
                Some((*custom_mode, *armed))
            }
            _ => None,
        })
        .collect();
    assert!(beats.len() > 60, "{} heartbeats", beats.len());
    let copter = Autopilot::ArduCopter;
    let modes: Vec<&str> = beats
        .iter()
        .map(|(mode, _)| copter.mode_name(*mode).unwrap())
        .collect();
    // On the ground in STABILIZE, then GUIDED for the flight and LAND at the end.
    assert_eq!(modes.first(), Some(&"STABILIZE"));
    assert!(
        modes.contains(&"GUIDED") && modes.last() == Some(&"LAND"),
        "{modes:?}"
    );
    assert!(beats.iter().any(|(_, armed)| *armed));
}

#[test]
fn every_gimbal_status_of_the_servo_mount_becomes_gimbal_state_despite_its_nan_rates() {
    let replay = replay();
    let statuses: Vec<usize> = replay
        .records
        .iter()
        .enumerate()
        .filter(|(_, r)| matches!(r.message, MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(_)))
        .map(|(i, _)| i)
        .collect();
    for &i in &statuses {
        let MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) = &replay.records[i].message else {
            unreachable!()
        };
        // What made the bridge reject every one of them before.
        assert_eq!(g.flags.bits(), 44);
        assert!(g.angular_velocity_y.is_nan() && g.delta_yaw.is_nan());
    }
    let states = gimbal_states(&replay);
    // All but the first, whose rate needs the one before it.
    assert_eq!(states.len(), statuses.len() - 1);
    assert!(replay
        .inbound
        .iter()
        .all(|(_, inbound)| !matches!(inbound, Inbound::Rejected(_))));
    for (i, g) in &states {
        let MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(status) = &replay.records[*i].message else {
            panic!("a gimbal state from another message")
        };
        let (roll, pitch, yaw) = euler(status.q);
        assert!((g.roll_rad - roll).abs() < 1e-6, "{g:?}");
        assert!((g.tilt_rad - (pitch + FRAC_PI_2)).abs() < 1e-6, "{g:?}");
        assert!((g.yaw_rad - yaw).abs() < 1e-6, "{g:?}");
        // On the companion's clock: the mapped boot time is never after the arrival.
        assert!(g.header.stamp_ns <= replay.records[*i].arrival_ns);
        assert!(replay.records[*i].arrival_ns - g.header.stamp_ns < 50_000_000);
    }
}

/// The median of the derived rates (yaw, tilt) of the states received between `from_s` and
/// `to_s` after the recording's start.
fn median_rates(replay: &Replay, from_s: f64, to_s: f64) -> (f64, f64) {
    let mut inside: Vec<(f64, f64)> = gimbal_states(replay)
        .into_iter()
        .filter(|(i, _)| (from_s..to_s).contains(&seconds_in(replay, *i)))
        .map(|(_, g)| (g.yaw_rate_rad_s, g.tilt_rate_rad_s))
        .collect();
    assert!(inside.len() > 20);
    let n = inside.len();
    inside.sort_by(|a, b| a.0.total_cmp(&b.0));
    let yaw = inside[n / 2].0;
    inside.sort_by(|a, b| a.1.total_cmp(&b.1));
    (yaw, inside[n / 2].1)
}

#[test]
fn the_derived_gimbal_rates_are_the_rates_the_recording_commanded() {
    let replay = replay();
    // The sent log: yaw 0.3 rad/s from 48.8 s, pitch -0.2 rad/s from 50.9 s, both reversed
    // from 52.9 s, zero from 54.9 s (2 s each at 20 Hz); their middles, clear of the edges.
    let (yaw, tilt) = median_rates(&replay, 49.3, 50.4);
    assert!(
        (yaw - 0.3).abs() < 0.01 && tilt.abs() < 0.01,
        "{yaw} {tilt}"
    );
    let (yaw, tilt) = median_rates(&replay, 51.4, 52.4);
    assert!(
        yaw.abs() < 0.01 && (tilt + 0.2).abs() < 0.01,
        "{yaw} {tilt}"
    );
    let (yaw, tilt) = median_rates(&replay, 53.4, 54.4);
    assert!(
        (yaw + 0.3).abs() < 0.01 && (tilt - 0.2).abs() < 0.01,
        "{yaw} {tilt}"
    );
    let (yaw, tilt) = median_rates(&replay, 55.4, 56.4);
    assert!(yaw.abs() < 0.01 && tilt.abs() < 0.01, "{yaw} {tilt}");
}

#[test]
fn read_as_body_frame_joints_the_mount_holds_its_earth_frame_pitch_while_the_vehicle_pitches() {
    let replay = replay();
    let mut uav: Option<UavState> = None;
    let (mut camera_pitch, mut vehicle_pitch) = (Vec::new(), Vec::new());
    for (i, inbound) in &replay.inbound {
        match inbound {
            Inbound::Uav(u) => uav = Some(*u),
            Inbound::Gimbal(g) if (57.0..65.0).contains(&seconds_in(&replay, *i)) => {
                let Some(u) = uav else { continue };
                let body = ned_from_body(&u);
                let joints = GimbalJoints {
                    yaw_rad: g.yaw_rad,
                    tilt_rad: g.tilt_rad,
                };
                let axis =
                    body * (base_from_cam_rolled(joints, g.roll_rad) * nalgebra::Vector3::z());
                camera_pitch.push((-axis.z).asin().to_degrees());
                vehicle_pitch.push(body.euler_angles().1.to_degrees());
            }
            _ => {}
        }
    }
    let spread = |v: &[f64]| {
        v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
    };
    // The guidance pitched the vehicle through some 20 degrees; the servo mount levelled the
    // camera against it, so the body-frame reading gives a steady earth-frame pitch.
    assert!(spread(&vehicle_pitch) > 15.0, "{}", spread(&vehicle_pitch));
    assert!(spread(&camera_pitch) < 2.0, "{}", spread(&camera_pitch));
}

#[test]
fn uav_state_follows_the_recorded_attitude_and_local_position() {
    let replay = replay();
    let mut attitude = None;
    let mut position = None;
    let (mut states, mut attitudes_after_origin) = (0, 0);
    for (i, inbound) in &replay.inbound {
        match &replay.records[*i].message {
            MavMessage::ATTITUDE(a) => {
                attitude = Some(a.clone());
                attitudes_after_origin += usize::from(position.is_some());
            }
            MavMessage::LOCAL_POSITION_NED(p) => position = Some(p.clone()),
            _ => {}
        }
        let Inbound::Uav(state) = inbound else {
            continue;
        };
        states += 1;
        let (a, p) = (attitude.as_ref().unwrap(), position.as_ref().unwrap());
        let (roll, pitch, yaw) = ned_from_body(state).euler_angles();
        let close = |ours: f64, theirs: f32| (ours - f64::from(theirs)).abs() < 1e-6;
        assert!(close(roll, a.roll) && close(pitch, a.pitch) && close(yaw, a.yaw));
        assert_eq!(state.body_rates_rad_s[1], f64::from(a.pitchspeed));
        // The position is the latest LOCAL_POSITION_NED carried to the attitude's time along
        // its velocity: within what 3 m/s covers in a 20 ms stream period.
        let recorded = [p.x, p.y, p.z].map(f64::from);
        for (ours, theirs) in state.position_ned_m.iter().zip(recorded) {
            assert!((ours - theirs).abs() < 0.08, "{state:?} {p:?}");
        }
        assert_eq!(state.velocity_ned_m_s, [p.vx, p.vy, p.vz].map(f64::from));
    }
    // A state for every ATTITUDE once the EKF has its origin and LOCAL_POSITION_NED streams
    // (35 s in).
    assert!(states > 1_700, "{states} states");
    assert_eq!(states, attitudes_after_origin);
}

/// SYS_STATUS, BATTERY_STATUS, GPS_RAW_INT, GPS_GLOBAL_ORIGIN and HOME_POSITION of the real
/// ArduCopter, as the vehicle's status says them: home and the EKF origin where SITL was
/// started (-35.363261, 149.165230, 584 m), SITL's GPS fix and its simulated battery.
#[test]
fn the_recorded_vehicle_status_has_its_home_origin_fix_and_battery() {
    let target = Target {
        system: 1,
        component: 1,
        gimbal_device_id: 0,
    };
    let mut receiver = Receiver::new(target, Overrides::default());
    for r in records() {
        receiver.receive(&r.header, &r.message, r.arrival_ns);
    }
    let mut status = VehicleStatus::default();
    receiver.vehicle().fill(&mut status);
    for point in [status.home, status.ekf_origin] {
        assert!(point.known, "{status:?}");
        assert!((point.latitude_deg + 35.363261).abs() < 1e-6, "{point:?}");
        assert!((point.longitude_deg - 149.165230).abs() < 1e-6, "{point:?}");
        assert!((point.altitude_amsl_m - 584.0).abs() < 1.0, "{point:?}");
    }
    assert!(
        matches!(
            status.gps_fix,
            GpsFix::Fix3d | GpsFix::RtkFixed | GpsFix::Dgps
        ),
        "{status:?}"
    );
    assert!((6..255).contains(&status.satellites), "{status:?}");
    let battery = status.battery;
    assert!(
        (10.0..13.0).contains(&battery.voltage_v) && battery.current_a >= 0.0,
        "{battery:?}"
    );
    assert!(
        (0.0..=100.0).contains(&battery.remaining_pct) && battery.consumed_mah >= 0.0,
        "{battery:?}"
    );
}

/// When the recording sent DO_GRIPPER release (param2 0), Unix ns, from the log of what was
/// sent beside the tlog.
fn release_sent_unix_ns() -> u64 {
    let sent = std::fs::read_to_string(TLOG.replace(".tlog", "-sent.jsonl")).unwrap();
    let line = sent
        .lines()
        .find(|l| l.contains("\"command\": 211") && l.contains("\"params\": [1, 0,"))
        .expect("the release in the sent log");
    let seconds: f64 = line
        .split("\"t_unix_s\": ")
        .nth(1)
        .and_then(|t| t.trim_end_matches('}').trim().parse().ok())
        .unwrap();
    (seconds * 1e9) as u64
}

/// The real gripper's answers, through the bridge's receive step and the payload tracker:
/// ACCEPTED at once, "Gripper load releasing", then "Gripper load released" once the servo
/// has moved (ArduPilot's `AP_Gripper_Servo`: half a second of travel).
#[test]
fn the_recorded_gripper_is_accepted_then_says_the_load_is_off_half_a_second_later() {
    let sent_ns = release_sent_unix_ns();
    let mut payload = PayloadTracker::new(ReleaseMethod::Gripper { instance: 1 });
    let command = ReleaseCommand {
        header: trackdrop_messages::Header {
            stamp_ns: sent_ns,
            ..Default::default()
        },
        ..Default::default()
    };
    payload.requested(&command, Some(sent_ns));
    let replay = replay();
    for (i, inbound) in &replay.inbound {
        let at = replay.records[*i].arrival_ns;
        if at < sent_ns {
            continue;
        }
        match inbound {
            Inbound::Ack {
                command: MavCmd::MAV_CMD_DO_GRIPPER,
                result,
            } => payload.answered(outcome_of(*result), at),
            Inbound::Text { text, .. } => payload.text(text, at),
            _ => {}
        }
    }
    let status = payload.status();
    assert_eq!(status.state, PayloadState::Released, "{status:?}");
    assert_eq!(status.outcome, CommandOutcome::Accepted);
    assert_eq!(status.evidence, ReleaseEvidence::StatusText);
    let answered_ms = (status.answered_ns - sent_ns) as f64 * 1e-6;
    let released_ms = (status.released_ns - sent_ns) as f64 * 1e-6;
    assert!(answered_ms < 100.0, "ACK after {answered_ms} ms");
    assert!(
        (400.0..800.0).contains(&released_ms),
        "released {released_ms} ms after the command"
    );
}
