use nalgebra::{Matrix3, Rotation3};
use trackdrop_geometry::frames::{base_from_cam, base_from_cam_rolled};
use trackdrop_geometry::GimbalJoints;

use super::*;
use crate::profile::Autopilot;

/// ArduPilot's mount, its quaternion read as `attitude` says.
fn mount(attitude: GimbalAttitude) -> MountConventions {
    MountConventions {
        attitude,
        ..Autopilot::ArduCopter.mount()
    }
}

const TARGET: Target = Target {
    system: 1,
    component: 1,
    gimbal_device_id: 1,
};

/// ArduPilot's servo mount as recorded: flags 44, rates and delta_yaw NaN.
fn ardupilot_status(
    time_boot_ms: u32,
    q: UnitQuaternion<f64>,
) -> GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
    GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
        time_boot_ms,
        q: [q.w, q.i, q.j, q.k].map(|v| v as f32),
        flags: GimbalDeviceFlags::from_bits_truncate(44),
        angular_velocity_x: f32::NAN,
        angular_velocity_y: f32::NAN,
        angular_velocity_z: f32::NAN,
        delta_yaw: f32::NAN,
        delta_yaw_velocity: f32::NAN,
        gimbal_device_id: 1,
        ..Default::default()
    }
}

fn euler(roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(
        roll_deg.to_radians(),
        pitch_deg.to_radians(),
        yaw_deg.to_radians(),
    )
}

#[test]
fn a_status_with_unknown_rates_gets_rates_from_successive_angles() {
    let mut reader = GimbalReader::default();
    let first = reader.read(
        1,
        &ardupilot_status(1_000, euler(0.0, -30.0, 10.0)),
        mount(GimbalAttitude::Joints),
        None,
    );
    assert_eq!(first, Err(Rejected::NoRateYet));
    // 20 ms later: pitch up 0.4 deg, yaw right 0.6 deg.
    let second = reader
        .read(
            2,
            &ardupilot_status(1_020, euler(0.0, -29.6, 10.6)),
            mount(GimbalAttitude::Joints),
            None,
        )
        .unwrap();
    assert!((second.tilt_rad - 60.4f64.to_radians()).abs() < 1e-6);
    assert!((second.yaw_rad - 10.6f64.to_radians()).abs() < 1e-6);
    assert!((second.tilt_rate_rad_s - 20f64.to_radians()).abs() < 1e-3);
    assert!((second.yaw_rate_rad_s - 30f64.to_radians()).abs() < 1e-3);
    // The same instant again keeps the rate; a wrap through 180 deg is a small step.
    let again = reader
        .read(
            3,
            &ardupilot_status(1_020, euler(0.0, -29.6, 10.6)),
            mount(GimbalAttitude::Joints),
            None,
        )
        .unwrap();
    assert_eq!(again.tilt_rate_rad_s, second.tilt_rate_rad_s);
    let mut wrapping = GimbalReader::default();
    let _ = wrapping.read(
        0,
        &ardupilot_status(0, euler(0.0, -30.0, 179.9)),
        mount(GimbalAttitude::Joints),
        None,
    );
    let across = wrapping
        .read(
            0,
            &ardupilot_status(20, euler(0.0, -30.0, -179.9)),
            mount(GimbalAttitude::Joints),
            None,
        )
        .unwrap();
    assert!(
        (across.yaw_rate_rad_s - 10f64.to_radians()).abs() < 1e-3,
        "{across:?}"
    );
}

#[test]
fn a_gap_or_a_reboot_starts_the_rates_again() {
    let mut reader = GimbalReader::default();
    let q = euler(0.0, -30.0, 0.0);
    let _ = reader.read(
        0,
        &ardupilot_status(1_000, q),
        mount(GimbalAttitude::Joints),
        None,
    );
    assert!(reader
        .read(
            0,
            &ardupilot_status(1_020, q),
            mount(GimbalAttitude::Joints),
            None
        )
        .is_ok());
    assert_eq!(
        reader.read(
            0,
            &ardupilot_status(5_000, q),
            mount(GimbalAttitude::Joints),
            None
        ),
        Err(Rejected::NoRateYet)
    );
    assert_eq!(
        reader.read(
            0,
            &ardupilot_status(10, q),
            mount(GimbalAttitude::Joints),
            None
        ),
        Err(Rejected::NoRateYet)
    );
}

#[test]
fn infinite_rates_and_quaternions_that_are_no_rotation_are_broken() {
    let mut reader = GimbalReader::default();
    let mut status = ardupilot_status(0, euler(0.0, -30.0, 0.0));
    status.angular_velocity_y = f32::INFINITY;
    assert!(matches!(
        reader.read(0, &status, mount(GimbalAttitude::Joints), None),
        Err(Rejected::NotFinite(_))
    ));
    let mut status = ardupilot_status(0, euler(0.0, -30.0, 0.0));
    status.q = [0.0, 0.0, 0.0, 0.0];
    assert!(matches!(
        reader.read(0, &status, mount(GimbalAttitude::Joints), None),
        Err(Rejected::NotARotation(_))
    ));
    status.q = [f32::NAN, 0.0, 0.0, 0.0];
    assert!(matches!(
        reader.read(0, &status, mount(GimbalAttitude::Joints), None),
        Err(Rejected::NotFinite(_))
    ));
}

/// The mount frame (x along the optical axis, y right, z down) from the camera's optical frame
/// (x right, y down, z along the axis), written out independently of the geometry crate.
fn mount_from_cam() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    ))
}

#[test]
fn body_frame_joints_with_roll_give_back_the_mounts_quaternion() {
    let mut reader = GimbalReader::default();
    let q = euler(-6.0, -52.0, 23.0);
    let mut status = ardupilot_status(0, q);
    status.angular_velocity_y = 0.0;
    status.angular_velocity_z = 0.0;
    let g = reader
        .read(0, &status, mount(GimbalAttitude::Joints), None)
        .unwrap();
    assert!((g.roll_rad - (-6f64).to_radians()).abs() < 1e-6);
    assert!((g.tilt_rad - 38f64.to_radians()).abs() < 1e-6);
    assert!((g.yaw_rad - 23f64.to_radians()).abs() < 1e-6);
    let joints = GimbalJoints {
        yaw_rad: g.yaw_rad,
        tilt_rad: g.tilt_rad,
    };
    let ours = base_from_cam_rolled(joints, g.roll_rad);
    let theirs = q.to_rotation_matrix() * mount_from_cam();
    assert!((ours.matrix() - theirs.matrix()).norm() < 1e-6);
}

#[test]
fn an_earth_frame_gimbal_is_turned_into_joints_through_the_attitude() {
    let body = euler(3.0, -7.0, 40.0);
    // The camera looks 40 degrees below the horizon, 25 degrees right of the nose.
    let (cam_pitch, rel_yaw) = ((-40f64).to_radians(), 25f64.to_radians());
    let mut status = ardupilot_status(
        0,
        UnitQuaternion::from_euler_angles(0.0, cam_pitch, rel_yaw),
    );
    status.flags = GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME;
    status.delta_yaw = rel_yaw as f32;
    status.angular_velocity_y = 0.0;
    status.delta_yaw_velocity = 0.0;
    let mut reader = GimbalReader::default();
    assert_eq!(
        reader.read(0, &status, mount(GimbalAttitude::Earth), None),
        Err(Rejected::NoAttitude)
    );
    let g = reader
        .read(0, &status, mount(GimbalAttitude::Earth), Some(body))
        .unwrap();
    // Independent check: the joints, through the body's attitude, give back that axis.
    let joints = GimbalJoints {
        yaw_rad: g.yaw_rad,
        tilt_rad: g.tilt_rad,
    };
    let axis = body * (base_from_cam(joints) * Vector3::z());
    let heading = 40f64.to_radians();
    let expected = Vector3::new(
        cam_pitch.cos() * (heading + rel_yaw).cos(),
        cam_pitch.cos() * (heading + rel_yaw).sin(),
        -cam_pitch.sin(),
    );
    assert!((axis - expected).norm() < 1e-5, "{axis} vs {expected}");
}

/// ArduPilot's servo output law (`AP_Mount_Servo::update_angle_outputs`): the body-frame pitch
/// servo is the earth-frame target less the lean rotated to the mount's yaw.
fn servo_pitch(target_pitch: f64, body: &UnitQuaternion<f64>, yaw_bf: f64) -> f64 {
    let (roll, pitch, _) = body.euler_angles();
    let (s, c) = (-yaw_bf).sin_cos();
    // Vector2f::rotate(-yaw) on (roll, pitch): y' = roll sin(-yaw) + pitch cos(-yaw).
    target_pitch - (roll * s + pitch * c)
}

#[test]
fn an_earth_frame_mount_turns_its_joint_at_the_wanted_rate_while_the_vehicle_moves() {
    let command = GimbalRateCommand {
        mode: trackdrop_messages::GimbalMode::Track,
        yaw_rate_rad_s: 0.3,
        tilt_rate_rad_s: -0.2,
        ..Default::default()
    };
    let earth = mount(GimbalAttitude::Joints);
    // The vehicle pitches and rolls at once, the camera looking right and ahead.
    let body_rates = Vector3::new(0.4, -0.5, 0.2);
    let body = euler(8.0, -12.0, 30.0);
    let gimbal_yaw = 0.9;
    let pose = MountPose {
        ned_from_body: body,
        body_rates_rad_s: body_rates,
        gimbal_yaw_rad: gimbal_yaw,
    };
    let Some(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(m)) =
        mount_rates(&command, earth, Some(&pose), TARGET)
    else {
        panic!()
    };
    assert_eq!(m.yaw_rate, 0.3);
    assert!(m.pitch.is_nan() && m.yaw.is_nan());
    // Step the vehicle and the mount 1 ms on: the servo's pitch moves at the wanted rate.
    let dt = 1e-3;
    let later_body = body * UnitQuaternion::from_scaled_axis(body_rates * dt);
    let target = -0.4;
    let before = servo_pitch(target, &body, gimbal_yaw);
    let after = servo_pitch(
        target + f64::from(m.pitch_rate) * dt,
        &later_body,
        gimbal_yaw + 0.3 * dt,
    );
    let joint_rate = (after - before) / dt;
    assert!((joint_rate - -0.2).abs() < 2e-3, "{joint_rate}");
    // A joint-rate mount gets the joint rate as it is.
    let joint = MountConventions {
        pitch_rate: PitchRateFrame::Joint,
        ..earth
    };
    let Some(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(j)) =
        mount_rates(&command, joint, None, TARGET)
    else {
        panic!()
    };
    assert_eq!(j.pitch_rate, -0.2);
    let nan = GimbalRateCommand {
        yaw_rate_rad_s: f64::NAN,
        ..command
    };
    assert!(
        mount_rates(&nan, joint, None, TARGET).is_none(),
        "NaN never reaches the autopilot"
    );
}
