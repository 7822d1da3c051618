use trackdrop_geometry::frames::base_from_cam;
use trackdrop_geometry::GimbalJoints;

use super::*;

const TARGET: Target = Target {
    system: 1,
    component: 1,
    gimbal_device_id: 0,
};

fn status(q: UnitQuaternion<f64>, delta_yaw: f32) -> GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
    GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
        q: [q.w, q.i, q.j, q.k].map(|v| v as f32),
        flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
        delta_yaw,
        delta_yaw_velocity: 0.1,
        angular_velocity_y: -0.2,
        ..Default::default()
    }
}

#[test]
fn joint_gimbal_pitch_from_the_horizon_becomes_tilt_from_nadir() {
    let assembler = StateAssembler::new(100_000_000);
    let q = UnitQuaternion::from_euler_angles(0.0, (-45f64).to_radians(), 10f64.to_radians());
    let g = assembler
        .gimbal(7, &status(q, 10f32.to_radians()), GimbalAttitude::Joints)
        .unwrap();
    assert!((g.tilt_rad - 45f64.to_radians()).abs() < 1e-6);
    assert!((g.yaw_rad - 10f64.to_radians()).abs() < 1e-6);
    assert_eq!(
        (g.yaw_rate_rad_s as f32, g.tilt_rate_rad_s as f32),
        (0.1, -0.2)
    );
    assert_eq!(g.header.stamp_ns, 7);
    // Straight down is tilt 0, the horizon tilt 90 degrees.
    let down = UnitQuaternion::from_euler_angles(0.0, -std::f64::consts::FRAC_PI_2 + 1e-9, 0.0);
    assert!(
        assembler
            .gimbal(0, &status(down, 0.0), GimbalAttitude::Joints)
            .unwrap()
            .tilt_rad
            .abs()
            < 1e-3
    );
}

#[test]
fn an_earth_frame_gimbal_is_turned_into_joints_through_the_attitude() {
    let mut assembler = StateAssembler::new(100_000_000);
    let (roll, pitch, heading) = (0.05f64, -0.12f64, 0.7f64);
    assembler
        .local_position(0, &LOCAL_POSITION_NED_DATA::default())
        .unwrap();
    assembler
        .attitude(
            0,
            &ATTITUDE_DATA {
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: heading as f32,
                ..Default::default()
            },
        )
        .unwrap();
    // The camera looks 40 degrees below the horizon, 25 degrees right of the nose.
    let (cam_pitch, rel_yaw) = ((-40f64).to_radians(), 25f64.to_radians());
    let q = UnitQuaternion::from_euler_angles(0.0, cam_pitch, rel_yaw);
    let g = assembler
        .gimbal(0, &status(q, rel_yaw as f32), GimbalAttitude::Earth)
        .unwrap();
    // Independent check: the joints, through the body's attitude, give back that axis.
    let body = UnitQuaternion::from_euler_angles(
        f64::from(roll as f32),
        f64::from(pitch as f32),
        f64::from(heading as f32),
    );
    let axis = body
        * (base_from_cam(GimbalJoints {
            yaw_rad: g.yaw_rad,
            tilt_rad: g.tilt_rad,
        }) * Vector3::z());
    let expected = Vector3::new(
        cam_pitch.cos() * (heading + rel_yaw).cos(),
        cam_pitch.cos() * (heading + rel_yaw).sin(),
        -cam_pitch.sin(),
    );
    assert!((axis - expected).norm() < 1e-5, "{axis} vs {expected}");
}

#[test]
fn the_state_carries_the_position_to_the_attitudes_time() {
    let mut assembler = StateAssembler::new(100_000_000);
    let attitude = ATTITUDE_DATA {
        pitchspeed: 0.3,
        ..Default::default()
    };
    assert_eq!(assembler.attitude(0, &attitude), Err(Rejected::NoPosition));
    assembler
        .local_position(
            1_000_000_000,
            &LOCAL_POSITION_NED_DATA {
                x: 10.0,
                z: -20.0,
                vx: 2.0,
                ..Default::default()
            },
        )
        .unwrap();
    let state = assembler.attitude(1_050_000_000, &attitude).unwrap();
    assert!((state.position_ned_m[0] - 10.1).abs() < 1e-6);
    assert!((state.height_above_ground_m - 20.0).abs() < 1e-6);
    assert_eq!(state.body_rates_rad_s[1] as f32, 0.3);
    assert_eq!(state.header.stamp_ns, 1_050_000_000);
    // Too old a position is not carried.
    assert_eq!(
        assembler.attitude(1_200_000_001, &attitude),
        Err(Rejected::NoPosition)
    );
    let broken = ATTITUDE_DATA {
        roll: f32::NAN,
        ..attitude
    };
    assert_eq!(
        assembler.attitude(1_050_000_000, &broken),
        Err(Rejected::NotFinite)
    );
}

#[test]
fn commands_become_the_messages_ardupilot_expects() {
    let rates = GimbalRateCommand {
        yaw_rate_rad_s: 0.2,
        tilt_rate_rad_s: -0.1,
        ..Default::default()
    };
    let Some(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(g)) = gimbal_rates(&rates, TARGET) else {
        panic!()
    };
    assert!(g.pitch.is_nan() && g.yaw.is_nan());
    assert_eq!((g.pitch_rate, g.yaw_rate), (-0.1, 0.2));
    let nan = GimbalRateCommand {
        yaw_rate_rad_s: f64::NAN,
        ..rates
    };
    assert!(
        gimbal_rates(&nan, TARGET).is_none(),
        "NaN never reaches the autopilot"
    );

    let setpoint = GuidanceSetpoint {
        kind: SetpointKind::Velocity,
        velocity_ned_m_s: [3.0, -1.0, 0.0],
        yaw_rad: f64::NAN,
        ..Default::default()
    };
    let Some(MavMessage::SET_POSITION_TARGET_LOCAL_NED(t)) = guidance(&setpoint, TARGET) else {
        panic!()
    };
    use PositionTargetTypemask as M;
    assert!(t
        .type_mask
        .contains(M::POSITION_TARGET_TYPEMASK_X_IGNORE | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE));
    assert!(!t
        .type_mask
        .intersects(M::POSITION_TARGET_TYPEMASK_VX_IGNORE));
    assert_eq!((t.vx, t.vy), (3.0, -1.0));
    let position = GuidanceSetpoint {
        kind: SetpointKind::Position,
        position_ned_m: [1.0, 2.0, -20.0],
        yaw_rad: 0.5,
        ..setpoint
    };
    let Some(MavMessage::SET_POSITION_TARGET_LOCAL_NED(t)) = guidance(&position, TARGET) else {
        panic!()
    };
    assert!(!t
        .type_mask
        .intersects(M::POSITION_TARGET_TYPEMASK_X_IGNORE | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE));
    assert_eq!((t.z, t.yaw), (-20.0, 0.5));

    assert_eq!(
        release(ReleaseMethod::Gripper { instance: 1 }).1[1],
        0.0,
        "GRIPPER_ACTION_RELEASE"
    );
    let (cmd, p) = release(ReleaseMethod::Servo {
        channel: 9,
        pwm_us: 1100,
    });
    assert_eq!(
        (cmd, p[0], p[1]),
        (MavCmd::MAV_CMD_DO_SET_SERVO, 9.0, 1100.0)
    );
}

#[test]
fn the_primary_track_reaches_the_gcs_as_a_geo_status_at_its_wgs84_position() {
    let uav = UavState {
        position_ned_m: [10.0, 5.0, -20.0],
        latitude_deg: 47.0,
        longitude_deg: 8.0,
        altitude_amsl_m: 520.0,
        ..Default::default()
    };
    let mut tracks = Tracks {
        primary_id: 3,
        has_primary: true,
        ..Default::default()
    };
    let track = trackdrop_messages::Track {
        id: 3,
        status: TrackStatus::Confirmed,
        // 100 m north of the UAV, on the ground 20 m below it.
        position_ned_m: [110.0, 5.0, 0.0],
        velocity_ned_m_s: [0.0, 2.0, 0.0],
        position_cov_m2: [4.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 9.0],
        velocity_cov_m2_s2: [0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.25],
        ..Default::default()
    };
    tracks.tracks.push(track).unwrap();
    let MavMessage::CAMERA_TRACKING_GEO_STATUS(g) = geo_status(&tracks, &uav) else {
        panic!()
    };
    // The meridian radius of curvature at 47 degrees, closed form: a(1-e^2)/(1-e^2 sin^2)^1.5.
    let (a, e2) = (6_378_137.0f64, 6.694_379_990_14e-3);
    let m = a * (1.0 - e2) / (1.0 - e2 * 47f64.to_radians().sin().powi(2)).powf(1.5);
    let dlat_deg = (100.0 / m).to_degrees();
    assert!(
        (f64::from(g.lat) * 1e-7 - (47.0 + dlat_deg)).abs() < 2e-7,
        "{}",
        g.lat
    );
    assert_eq!(g.lon, 80_000_000);
    assert!((g.alt - 500.0).abs() < 0.01, "{}", g.alt);
    assert_eq!((g.h_acc, g.v_acc, g.vel_acc), (2.0, 3.0, 0.5));
    assert!((g.hdg - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    assert!((g.dist - (100f32.powi(2) + 20f32.powi(2)).sqrt()).abs() < 1e-3);
    assert_eq!(
        g.tracking_status,
        CameraTrackingStatusFlags::CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
    );

    tracks.has_primary = false;
    let MavMessage::CAMERA_TRACKING_GEO_STATUS(idle) = geo_status(&tracks, &uav) else {
        panic!()
    };
    assert_eq!(
        idle.tracking_status,
        CameraTrackingStatusFlags::CAMERA_TRACKING_STATUS_FLAGS_IDLE
    );
    assert!(idle.alt.is_nan());
}
