use std::path::Path;

use mavlink::dialects::ardupilotmega::{
    GimbalManagerFlags, MavCmd, MavFrame, MavMessage, MavModeFlag, MavResult,
    PositionTargetTypemask, COMMAND_LONG_DATA, GIMBAL_MANAGER_SET_PITCHYAW_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MavHeader, MavlinkReader};
use nalgebra::{UnitQuaternion, Vector3};
use trackdrop_sim::autopilot::{Autopilot, FlightMode};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::world::World;

use super::*;

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

struct Sitl {
    face: MavlinkFace,
    autopilot: Autopilot,
    world: World,
    scenario: Scenario,
}

impl Sitl {
    fn new(edit: impl FnOnce(&mut Scenario)) -> Self {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/drop-20m.toml");
        let mut scenario = Scenario::load(&path).unwrap();
        edit(&mut scenario);
        Self {
            face: MavlinkFace::new(&scenario.autopilot),
            autopilot: Autopilot::new(scenario.airborne_at_start())
                .with_gripper_delay(scenario.autopilot.gripper_delay_s),
            world: World::new(scenario.world.clone(), scenario.seed),
            scenario,
        }
    }

    /// Sends `message` as bytes on the wire would carry it, and returns the answers.
    fn send(&mut self, message: MavMessage) -> Vec<MavMessage> {
        let mut bytes = Vec::new();
        mavlink::write_v2_msg(&mut bytes, GCS, &message).unwrap();
        let (header, decoded) = MavlinkReader::new(bytes.as_slice())
            .read_any_message::<MavMessage>()
            .unwrap();
        assert_eq!(header, GCS);
        self.face
            .handle(header, &decoded, &mut self.autopilot, &mut self.world, 1)
            .into_iter()
            .map(|o| o.message)
            .collect()
    }

    fn command(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        let answers = self.send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }));
        match answers.first() {
            Some(MavMessage::COMMAND_ACK(ack)) => {
                assert_eq!(ack.command, command);
                assert_eq!((ack.target_system, ack.target_component), (255, 190));
                ack.result
            }
            other => panic!("no COMMAND_ACK first but {other:?}"),
        }
    }

    /// Flies `seconds`, collecting the telemetry that comes due.
    fn fly(&mut self, seconds: f64) -> Vec<MavMessage> {
        let mut out = Vec::new();
        let steps = (seconds / self.scenario.step_s).round() as usize;
        for _ in 0..steps {
            let commands = self.autopilot.commands(
                &self.world,
                &self.scenario.mission,
                &self.scenario.gimbal_script,
            );
            self.world.step(self.scenario.step_s, &commands);
            self.autopilot.actuate(&mut self.world);
            out.extend(
                self.face
                    .due(&self.autopilot, &mut self.world)
                    .into_iter()
                    .map(|o| o.message),
            );
        }
        out
    }
}

fn count(messages: &[MavMessage], id: u32) -> usize {
    messages.iter().filter(|m| m.message_id() == id).count()
}

#[test]
fn set_message_interval_sets_the_stream_rate() {
    let mut sitl = Sitl::new(|_| {});
    let before = sitl.fly(5.0);
    assert!(
        (19..=21).contains(&count(&before, 30)),
        "{}",
        count(&before, 30)
    );
    assert!((5..=6).contains(&count(&before, 0)), "heartbeat at 1 Hz");
    let result = sitl.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    let after = sitl.fly(5.0);
    assert!(
        (249..=251).contains(&count(&after, 30)),
        "{}",
        count(&after, 30)
    );
    // -1 turns a stream off; an id that is not streamed is refused.
    sitl.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(count(&sitl.fly(2.0), 30), 0);
    let refused = sitl.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [999.0, 1e5, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(refused, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn the_telemetry_reports_the_world_in_mavlink_units() {
    let mut sitl = Sitl::new(|s| s.world.sensors = trackdrop_sim::sensors::SensorModel::perfect());
    let telemetry = sitl.fly(3.0);
    let truth = sitl.world.truth();
    let last = |id: u32| {
        telemetry
            .iter()
            .rev()
            .find(|m| m.message_id() == id)
            .unwrap()
            .clone()
    };
    let MavMessage::GLOBAL_POSITION_INT(g) = last(33) else {
        unreachable!()
    };
    let MavMessage::LOCAL_POSITION_NED(l) = last(32) else {
        unreachable!()
    };
    let MavMessage::HEARTBEAT(h) = last(0) else {
        unreachable!()
    };
    // 20 m above home, in mm; cm/s; degrees 1e7.
    assert!((f64::from(g.relative_alt) / 1e3 - 20.0).abs() < 0.5);
    assert!((f64::from(g.vx) / 100.0 - truth.vehicle.velocity_ned_m_s.x).abs() < 0.2);
    let home = sitl.scenario.autopilot.home;
    let north_m = (f64::from(g.lat) * 1e-7 - home.latitude_deg).to_radians() * 6_371_000.0;
    assert!(
        (north_m - f64::from(l.x)).abs() < 0.3,
        "{north_m} vs {}",
        l.x
    );
    assert_eq!(h.custom_mode, custom_mode(FlightMode::Auto));
    assert!(h
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
}

#[test]
fn gimbal_pitch_is_from_the_horizon_and_nan_leaves_a_field_alone() {
    let mut sitl = Sitl::new(|_| {});
    let set = |pitch: f32, yaw: f32| {
        MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(GIMBAL_MANAGER_SET_PITCHYAW_DATA {
            flags: GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME,
            pitch,
            yaw,
            pitch_rate: f32::NAN,
            yaw_rate: f32::NAN,
            target_system: 1,
            target_component: 1,
            gimbal_device_id: 0,
        })
    };
    sitl.send(set((-45f32).to_radians(), 10f32.to_radians()));
    sitl.fly(4.0);
    let angles = sitl.world.truth().gimbal.angles;
    assert!(
        (angles.tilt_rad - 45f64.to_radians()).abs() < 0.01,
        "{angles:?}"
    );
    assert!((angles.yaw_rad - 10f64.to_radians()).abs() < 0.01);
    // Only the yaw changes; the pitch stays at -45.
    sitl.send(set(f32::NAN, (-20f32).to_radians()));
    let telemetry = sitl.fly(4.0);
    let angles = sitl.world.truth().gimbal.angles;
    assert!((angles.tilt_rad - 45f64.to_radians()).abs() < 0.01);
    assert!((angles.yaw_rad + 20f64.to_radians()).abs() < 0.01);
    let Some(MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(status)) =
        telemetry.iter().rev().find(|m| m.message_id() == 285)
    else {
        panic!("no gimbal status")
    };
    let [w, x, y, z] = status.q.map(f64::from);
    let (_, pitch, yaw) =
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)).euler_angles();
    assert!(
        (pitch + 45f64.to_radians()).abs() < 0.01,
        "{}",
        pitch.to_degrees()
    );
    assert!((yaw + 20f64.to_radians()).abs() < 0.01);
    // The command form takes degrees, and rates when no angle is given.
    let result = sitl.command(
        MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        [f32::NAN, f32::NAN, 5.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    sitl.fly(2.0);
    let raised = sitl.world.truth().gimbal.angles.tilt_rad - 45f64.to_radians();
    assert!(
        (raised - 10f64.to_radians()).abs() < 0.02,
        "{}",
        raised.to_degrees()
    );
}

/// A type mask that ignores everything (accelerations, yaw) but `keep`.
fn ignore_all_but(keep: PositionTargetTypemask) -> PositionTargetTypemask {
    PositionTargetTypemask::all()
        .difference(keep | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_FORCE_SET)
}

fn velocity(v: [f32; 3]) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        vx: v[0],
        vy: v[1],
        vz: v[2],
        type_mask: ignore_all_but(VELOCITY_BITS),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

#[test]
fn setpoints_are_obeyed_in_guided_only_and_time_out_as_ardupilots() {
    let mut sitl = Sitl::new(|_| {});
    sitl.send(velocity([0.0, 3.0, 0.0]));
    sitl.fly(3.0);
    assert_eq!(
        sitl.face.counters.ignored, 1,
        "AUTO ignores guided setpoints"
    );
    assert!(sitl.world.vehicle().velocity_ned_m_s.y.abs() < 0.1);
    let result = sitl.command(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
    sitl.send(velocity([0.0, 3.0, 0.0]));
    sitl.fly(2.5);
    let v = sitl.world.vehicle().velocity_ned_m_s;
    assert!((v.y - 3.0).abs() < 0.5 && v.x.abs() < 0.5, "{v}");
    // Not renewed for 3 s: the vehicle stops.
    sitl.fly(10.0);
    assert!(sitl.world.vehicle().velocity_ned_m_s.norm() < 0.2);
}

#[test]
fn the_gripper_releases_once_after_its_travel_time() {
    let mut sitl = Sitl::new(|s| s.autopilot.gripper_delay_s = 0.05);
    sitl.fly(1.0);
    let released = sitl.command(
        MavCmd::MAV_CMD_DO_GRIPPER,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(released, MavResult::MAV_RESULT_ACCEPTED);
    let t0 = sitl.world.time_s();
    let text = |m: &MavMessage| match m {
        MavMessage::STATUSTEXT(t) => t.text.to_str().ok().map(|t| t.to_owned()),
        _ => None,
    };
    let travel = sitl.fly(0.045);
    assert!(matches!(
        sitl.world.payload(),
        trackdrop_sim::payload::Payload::Carried
    ));
    assert!(
        travel
            .iter()
            .filter_map(text)
            .all(|t| t != GRIPPER_RELEASED_TEXT),
        "the load is still on"
    );
    let off = sitl.fly(0.01);
    assert!(
        off.iter()
            .filter_map(text)
            .any(|t| t == GRIPPER_RELEASED_TEXT),
        "ArduPilot says so once the servo has moved"
    );
    let trackdrop_sim::payload::Payload::Falling {
        released_at_s: released_at,
        ..
    } = *sitl.world.payload()
    else {
        panic!("not released 55 ms after the command")
    };
    assert!(
        (released_at - (t0 + 0.05)).abs() < 0.006,
        "{released_at} vs {t0}"
    );
    assert!(matches!(
        sitl.world.payload(),
        trackdrop_sim::payload::Payload::Falling { .. }
    ));
    let again = sitl.command(
        MavCmd::MAV_CMD_DO_SET_SERVO,
        [9.0, 1100.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(again, MavResult::MAV_RESULT_DENIED);
    sitl.fly(3.0);
    assert!(sitl.world.payload().impact().is_some());
}

#[test]
fn from_the_ground_it_arms_and_takes_off_in_guided() {
    let mut sitl = Sitl::new(|s| s.world.start_ned_m = Vector3::zeros());
    let guided = [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let takeoff = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0];
    assert_eq!(
        sitl.command(MavCmd::MAV_CMD_DO_SET_MODE, guided),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        sitl.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "not armed"
    );
    sitl.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(
        sitl.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff),
        MavResult::MAV_RESULT_ACCEPTED
    );
    sitl.fly(20.0);
    assert!((sitl.world.vehicle().position_ned_m.z + 10.0).abs() < 0.2);
    assert_eq!(
        sitl.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "already airborne"
    );
}

#[test]
fn messages_for_another_system_are_left_alone() {
    let mut sitl = Sitl::new(|_| {});
    let answers = sitl.send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_DO_GRIPPER,
        target_system: 7,
        ..Default::default()
    }));
    assert!(answers.is_empty());
    assert!(matches!(
        sitl.world.payload(),
        trackdrop_sim::payload::Payload::Carried
    ));
}

#[test]
fn a_global_position_target_is_flown_to_through_the_home_point() {
    use mavlink::dialects::ardupilotmega::SET_POSITION_TARGET_GLOBAL_INT_DATA;
    let mut sitl = Sitl::new(|s| s.world.sensors = trackdrop_sim::sensors::SensorModel::perfect());
    sitl.command(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let home = sitl.scenario.autopilot.home;
    // 30 m north and 10 m east of home, 25 m above it.
    let goal = Home(home).to_wgs84(&Vector3::new(30.0, 10.0, -25.0));
    #[allow(deprecated)]
    let frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    sitl.send(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
        SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: (goal.latitude_deg * 1e7).round() as i32,
            lon_int: (goal.longitude_deg * 1e7).round() as i32,
            alt: 25.0,
            type_mask: ignore_all_but(POSITION_BITS),
            target_system: 1,
            target_component: 1,
            coordinate_frame: frame,
            ..Default::default()
        },
    ));
    sitl.fly(60.0);
    let p = sitl.world.vehicle().position_ned_m;
    assert!((p - Vector3::new(30.0, 10.0, -25.0)).norm() < 0.2, "{p}");
}

#[test]
fn every_flight_mode_is_an_arducopter_mode_by_its_number() {
    for (mode, number) in [
        (FlightMode::Stabilize, 0),
        (FlightMode::Auto, 3),
        (FlightMode::Guided, 4),
        (FlightMode::Loiter, 5),
        (FlightMode::Land, 9),
    ] {
        assert_eq!(custom_mode(mode), number);
        assert_eq!(super::mode_from_custom(number), Some(mode));
    }
    assert_eq!(super::mode_from_custom(6), None, "RTL is not simulated");
}

#[test]
fn the_vehicle_status_streams_once_asked_for_with_the_battery_draining_in_flight() {
    let mut sitl = Sitl::new(|_| ());
    let status_ids = [1, 24, 147, 49, 242, 245];
    let ids = |messages: &[MavMessage]| {
        let mut ids: Vec<u32> = messages.iter().map(|m| m.message_id()).collect();
        ids.sort();
        ids.dedup();
        ids
    };
    let quiet = sitl.fly(2.0);
    assert!(
        ids(&quiet).iter().all(|id| !status_ids.contains(id)),
        "nothing before it is asked for"
    );
    for id in status_ids {
        let interval = [id as f32, 500_000.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(
            sitl.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, interval),
            MavResult::MAV_RESULT_ACCEPTED
        );
    }
    let first = sitl.fly(2.0);
    for id in status_ids {
        let n = first.iter().filter(|m| m.message_id() == id).count();
        assert!((4..=5).contains(&n), "{n} of {id} in 2 s at 2 Hz");
    }
    let battery = |messages: &[MavMessage]| {
        messages
            .iter()
            .rev()
            .find_map(|m| match m {
                MavMessage::SYS_STATUS(s) => Some((s.voltage_battery, s.current_battery)),
                _ => None,
            })
            .unwrap()
    };
    let consumed = |messages: &[MavMessage]| {
        messages
            .iter()
            .rev()
            .find_map(|m| match m {
                MavMessage::BATTERY_STATUS(b) => Some(b.current_consumed),
                _ => None,
            })
            .unwrap()
    };
    // The scenario starts in the air: 18 A, 5 mAh a second.
    let (volts_before, current) = battery(&first);
    assert_eq!(current, 1800);
    let later = sitl.fly(36.0);
    let (volts_after, _) = battery(&later);
    let drained = consumed(&later) - consumed(&first);
    assert!((175..=185).contains(&drained), "{drained} mAh in 36 s");
    assert!(
        volts_after < volts_before,
        "{volts_after} mV after {volts_before}"
    );
    let landed = later.iter().rev().find_map(|m| match m {
        MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
        _ => None,
    });
    assert_eq!(
        landed,
        Some(mavlink::dialects::ardupilotmega::MavLandedState::MAV_LANDED_STATE_IN_AIR)
    );
    let home = later.iter().find_map(|m| match m {
        MavMessage::HOME_POSITION(h) => Some(h),
        _ => None,
    });
    let expected = sitl.scenario.autopilot.home;
    let home = home.unwrap();
    assert!((deg_from_deg_e7(home.latitude) - expected.latitude_deg).abs() < 1e-7);
}
