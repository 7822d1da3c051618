use super::*;

const TARGET: Target = Target {
    system: 1,
    component: 1,
    gimbal_device_id: 0,
};

#[test]
fn commands_become_the_messages_ardupilot_expects() {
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
