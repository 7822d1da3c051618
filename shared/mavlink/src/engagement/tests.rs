use mavlink::dialects::ardupilotmega::PositionTargetTypemask;
use nalgebra::{UnitQuaternion, Vector3};
use trackdrop_messages::SetpointKind;

use super::*;
use crate::profile::{GimbalAttitude, PitchRateFrame, PrimaryControl, RateMessage};

const TARGET: Target = Target {
    system: 1,
    component: 1,
    gimbal_device_id: 1,
};
const COPTER: Option<Autopilot> = Some(Autopilot::ArduCopter);
const MS: u64 = 1_000_000;
const LOITER: u32 = 5;
const GUIDED: u32 = 4;

fn engagement() -> Engagement {
    Engagement::new(
        EngagementConfig {
            guided_on_guidance: true,
            guidance_gap_ns: 1_000 * MS,
            mode_request_interval_ns: 1_000 * MS,
            own_ids: (1, 191),
        },
        TARGET,
    )
}

fn north_at_3() -> GuidanceSetpoint {
    GuidanceSetpoint {
        kind: SetpointKind::Velocity,
        velocity_ned_m_s: [3.0, 0.0, 0.0],
        yaw_rad: f64::NAN,
        ..Default::default()
    }
}

fn sent_setpoints(actions: &[Action]) -> Vec<(f32, PositionTargetTypemask)> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(t)) => {
                Some((t.yaw, t.type_mask))
            }
            _ => None,
        })
        .collect()
}

fn commands(actions: &[Action]) -> Vec<&'static str> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Command(c) => Some(c.what),
            _ => None,
        })
        .collect()
}

#[test]
fn guidance_without_a_yaw_holds_the_heading_the_engagement_started_with() {
    let mut e = engagement();
    e.heartbeat(GUIDED, COPTER, 0);
    let first = e.guidance(&north_at_3(), Some(-0.12), COPTER, 10 * MS);
    // The vehicle has turned a little since; the held heading stays the first.
    let later = e.guidance(&north_at_3(), Some(0.3), COPTER, 60 * MS);
    for actions in [&first, &later] {
        let [(yaw, mask)] = sent_setpoints(actions)[..] else {
            panic!("{actions:?}")
        };
        assert_eq!(yaw, -0.12f32);
        assert!(!mask.contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE));
    }
    // A yaw the planner gives is sent as it is.
    let asked = GuidanceSetpoint {
        yaw_rad: 1.0,
        ..north_at_3()
    };
    let [(yaw, _)] = sent_setpoints(&e.guidance(&asked, Some(0.3), COPTER, 110 * MS))[..] else {
        panic!()
    };
    assert_eq!(yaw, 1.0);
}

#[test]
fn the_guided_mode_is_asked_for_by_the_autopilots_number_once_a_second() {
    let mut e = engagement();
    e.heartbeat(LOITER, COPTER, 0);
    let actions = e.guidance(&north_at_3(), Some(0.0), COPTER, 10 * MS);
    let [Action::Command(c), Action::Send(_)] = &actions[..] else {
        panic!("{actions:?}")
    };
    assert_eq!(c.command, MavCmd::MAV_CMD_DO_SET_MODE);
    assert_eq!((c.params[0], c.params[1]), (1.0, 4.0));
    assert!(commands(&e.guidance(&north_at_3(), Some(0.0), COPTER, 500 * MS)).is_empty());
    assert_eq!(
        commands(&e.guidance(&north_at_3(), Some(0.0), COPTER, 1_020 * MS)),
        ["set GUIDED"]
    );
    // ArduPlane's GUIDED is 15.
    let mut plane = engagement();
    let plane_actions = plane.guidance(&north_at_3(), Some(0.0), Some(Autopilot::ArduPlane), 0);
    let Action::Command(c) = &plane_actions[0] else {
        panic!()
    };
    assert_eq!(c.params[1], 15.0);
    // Without knowing the autopilot, nothing is flown.
    assert_eq!(
        engagement().guidance(&north_at_3(), Some(0.0), None, 0),
        [Action::Refused(
            "guidance to an autopilot whose guided mode is unknown: not sent"
        )]
    );
}

#[test]
fn a_mode_change_the_bridge_did_not_ask_for_ends_the_engagement_until_guidance_pauses() {
    let mut e = engagement();
    e.heartbeat(LOITER, COPTER, 0);
    e.guidance(&north_at_3(), Some(0.0), COPTER, 10 * MS);
    // The vehicle goes into GUIDED as asked: no override.
    assert_eq!(e.heartbeat(GUIDED, COPTER, 100 * MS), None);
    e.guidance(&north_at_3(), Some(0.0), COPTER, 150 * MS);
    assert!(e.engaged(150 * MS));
    // The safety pilot switches to LOITER.
    let taken = e.heartbeat(LOITER, COPTER, 200 * MS);
    assert_eq!(
        taken,
        Some(PilotOverride {
            at_ns: 200 * MS,
            mode: LOITER
        })
    );
    assert!(!e.engaged(200 * MS));
    assert_eq!(e.last_override(), taken);
    // The planner has not seen it yet and keeps sending: nothing is sent, GUIDED not asked.
    for t in [250, 600, 1_100] {
        assert_eq!(
            e.guidance(&north_at_3(), Some(0.0), COPTER, t * MS),
            [Action::Refused(
                "guidance after the pilot took over: not sent"
            )]
        );
    }
    // Once the guidance has paused for the gap, a new engagement may begin.
    let resumed = e.guidance(&north_at_3(), Some(0.5), COPTER, 2_200 * MS);
    assert_eq!(commands(&resumed), ["set GUIDED"]);
    assert_eq!(sent_setpoints(&resumed)[0].0, 0.5);
}

#[test]
fn mode_changes_without_guidance_are_nobodys_override() {
    let mut e = engagement();
    e.heartbeat(LOITER, COPTER, 0);
    assert_eq!(e.heartbeat(GUIDED, COPTER, 100 * MS), None);
    assert_eq!(e.heartbeat(LOITER, COPTER, 200 * MS), None);
    // Guidance that stopped long ago does not make a later mode change an override.
    e.guidance(&north_at_3(), Some(0.0), COPTER, 300 * MS);
    assert_eq!(e.heartbeat(GUIDED, COPTER, 400 * MS), None);
    assert_eq!(e.heartbeat(LOITER, COPTER, 5_000 * MS), None);
}

fn rates(mode: GimbalMode) -> GimbalRateCommand {
    GimbalRateCommand {
        mode,
        yaw_rate_rad_s: 0.2,
        tilt_rate_rad_s: -0.1,
        ..Default::default()
    }
}

const JOINT_MOUNT: MountConventions = MountConventions {
    attitude: GimbalAttitude::Joints,
    pitch_rate: PitchRateFrame::Joint,
    reports_rates: true,
    rate_message: RateMessage::PitchYaw,
    primary: PrimaryControl::Sender,
};

#[test]
fn holding_sends_nothing_and_the_gimbal_is_taken_and_given_back_around_tracking() {
    let mut e = engagement();
    assert!(e
        .gimbal(&rates(GimbalMode::Hold), Some(JOINT_MOUNT), None)
        .is_empty());
    let tracking = e.gimbal(&rates(GimbalMode::Track), Some(JOINT_MOUNT), None);
    let [Action::Command(take), Action::Send(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(g))] =
        &tracking[..]
    else {
        panic!("{tracking:?}")
    };
    assert_eq!(take.command, MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE);
    assert_eq!((take.params[0], take.params[6]), (-2.0, 1.0));
    assert_eq!((g.pitch_rate, g.yaw_rate), (-0.1, 0.2));
    // Control is taken once.
    assert_eq!(
        e.gimbal(&rates(GimbalMode::Search), Some(JOINT_MOUNT), None)
            .len(),
        1
    );
    let held = e.gimbal(&rates(GimbalMode::Hold), Some(JOINT_MOUNT), None);
    let [Action::Send(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(stop)), Action::Command(give)] =
        &held[..]
    else {
        panic!("{held:?}")
    };
    assert_eq!((stop.pitch_rate, stop.yaw_rate), (0.0, 0.0));
    assert_eq!(give.params[0], -3.0);
    assert!(e
        .gimbal(&rates(GimbalMode::Hold), Some(JOINT_MOUNT), None)
        .is_empty());
}

#[test]
fn an_earth_frame_mount_is_not_commanded_without_the_attitude() {
    let mut e = engagement();
    let earth = MountConventions {
        pitch_rate: PitchRateFrame::Earth,
        ..JOINT_MOUNT
    };
    let [Action::Refused(_)] = e.gimbal(&rates(GimbalMode::Track), Some(earth), None)[..] else {
        panic!()
    };
    let pose = MountPose {
        ned_from_body: UnitQuaternion::identity(),
        body_rates_rad_s: Vector3::zeros(),
        gimbal_yaw_rad: 0.0,
    };
    assert_eq!(
        e.gimbal(&rates(GimbalMode::Track), Some(earth), Some(&pose))
            .len(),
        2
    );
}
