use proptest::prelude::*;

use super::*;
use crate::frames::ned_from_body_euler;

fn level_pose(height: f64, heading: f64, joints: GimbalJoints) -> Pose {
    Pose {
        position_ned_m: Vector3::new(0.0, 0.0, -height),
        ned_from_body: ned_from_body_euler(0.0, 0.0, heading),
        velocity_ned_m_s: Vector3::zeros(),
        body_rates_rad_s: Vector3::zeros(),
        joints,
        gimbal_roll_rad: 0.0,
        joint_rates_rad_s: (0.0, 0.0),
    }
}

fn paper_geolocator() -> Geolocator {
    Geolocator {
        camera: CameraModel::ideal(500.0, 640, 480).unwrap(),
        mount: Mount::default(),
        ground: Ground::Flat { down_m: 0.0 },
        horizon_margin_rad: 2f64.to_radians(),
    }
}

#[test]
fn eqs_4_to_9_for_a_level_uav_looking_straight_down() {
    // Eq 4-5: tan(phi) = -(rho_x - W/2)/f and tan(theta) = -(rho_y - H/2)/f give the target's
    // offset in the camera frame per metre of depth; eq 8 scales by the height. Heading north,
    // image right is east and image down is south.
    let (h, f) = (80.0, 500.0);
    let (rho_x, rho_y) = (420.0, 200.0);
    let fix = paper_geolocator()
        .locate(
            Vector2::new(rho_x, rho_y),
            &level_pose(h, 0.0, GimbalJoints::default()),
        )
        .unwrap();
    let east = h * (rho_x - 320.0) / f;
    let north = -h * (rho_y - 240.0) / f;
    assert!(
        (fix.point_ned_m - Vector3::new(north, east, 0.0)).norm() < 1e-9,
        "{}",
        fix.point_ned_m
    );
    assert!((fix.features.height_m - h).abs() < 1e-12);
}

#[test]
fn the_centre_pixel_of_a_tilted_gimbal_lands_h_tan_tilt_ahead_and_turns_with_yaw_and_heading() {
    let (h, tilt, yaw, heading) = (20.0, 0.6, 0.4, 1.1);
    let fix = paper_geolocator()
        .locate(
            Vector2::new(320.0, 240.0),
            &level_pose(
                h,
                heading,
                GimbalJoints {
                    yaw_rad: yaw,
                    tilt_rad: tilt,
                },
            ),
        )
        .unwrap();
    let bearing = heading + yaw;
    let expected = Vector3::new(bearing.cos(), bearing.sin(), 0.0) * h * tilt.tan();
    assert!((fix.point_ned_m - expected).norm() < 1e-9);
    // The line of sight's elevation is the complement of the tilt.
    assert!((fix.features.los_elevation_rad - (std::f64::consts::FRAC_PI_2 - tilt)).abs() < 1e-12);
}

#[test]
fn the_lever_arm_shifts_the_fix_by_itself_for_a_level_uav() {
    let mut geolocator = paper_geolocator();
    let pose = level_pose(
        30.0,
        0.7,
        GimbalJoints {
            yaw_rad: 0.2,
            tilt_rad: 0.3,
        },
    );
    let without = geolocator
        .locate(Vector2::new(100.0, 300.0), &pose)
        .unwrap();
    geolocator.mount.lever_arm_in_body_m = Vector3::new(0.3, -0.1, 0.0);
    let with = geolocator
        .locate(Vector2::new(100.0, 300.0), &pose)
        .unwrap();
    let arm_in_ned = pose.ned_from_body * Vector3::new(0.3, -0.1, 0.0);
    assert!((with.point_ned_m - without.point_ned_m - arm_in_ned).norm() < 1e-9);
}

#[test]
fn a_ray_above_the_horizon_margin_is_refused() {
    let pose = level_pose(
        20.0,
        0.0,
        GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: 1.5,
        },
    );
    let err = paper_geolocator()
        .locate(Vector2::new(320.0, 10.0), &pose)
        .unwrap_err();
    assert!(
        matches!(err, GeolocateError::Ground(GroundError::NearHorizon { .. })),
        "{err}"
    );
}

#[test]
fn a_non_finite_pose_is_an_error_not_a_point() {
    let mut pose = level_pose(20.0, 0.0, GimbalJoints::default());
    pose.position_ned_m.x = f64::NAN;
    assert_eq!(
        paper_geolocator().locate(Vector2::new(320.0, 240.0), &pose),
        Err(GeolocateError::Pose("position or attitude"))
    );
}

fn distorted() -> Geolocator {
    Geolocator {
        camera: crate::camera::tests::distorted_camera(),
        mount: Mount {
            body_from_base: UnitQuaternion::from_euler_angles(0.01, -0.02, 0.03),
            lever_arm_in_body_m: Vector3::new(0.2, 0.0, 0.1),
        },
        ground: Ground::Flat { down_m: 3.0 },
        horizon_margin_rad: 1f64.to_radians(),
    }
}

proptest! {
    #[test]
    fn pixel_to_ground_to_pixel_round_trips_within_a_micro_pixel(
        u in 0.0f64..639.0, v in 0.0f64..479.0,
        roll in -0.3f64..0.3, pitch in -0.3f64..0.3, heading in -3.1f64..3.1,
        yaw in -3.1f64..3.1, tilt in -0.8f64..0.8, height in 5.0f64..120.0,
    ) {
        let geolocator = distorted();
        let pose = Pose {
            position_ned_m: Vector3::new(12.0, -7.0, -height),
            ned_from_body: ned_from_body_euler(roll, pitch, heading),
            velocity_ned_m_s: Vector3::new(3.0, 4.0, 0.0),
            body_rates_rad_s: Vector3::new(0.0, 0.1, 0.0),
            joints: GimbalJoints { yaw_rad: yaw, tilt_rad: tilt },
            gimbal_roll_rad: 0.0,
            joint_rates_rad_s: (0.3, 0.4),
        };
        match geolocator.locate(Vector2::new(u, v), &pose) {
            Ok(fix) => {
                prop_assert!((fix.point_ned_m.z - 3.0).abs() < 1e-9);
                let back = geolocator.pixel_of(&fix.point_ned_m, &pose).unwrap();
                prop_assert!((back - Vector2::new(u, v)).norm() < 1e-6, "{back} vs ({u}, {v})");
                prop_assert!((fix.features.gimbal_rate_rad_s - 0.5).abs() < 1e-12);
                prop_assert!((fix.features.ground_speed_m_s - 5.0).abs() < 1e-12);
            }
            // Poses that look above the horizon margin are refused, never answered wrongly.
            Err(GeolocateError::Ground(GroundError::NearHorizon { elevation_deg, .. })) => prop_assert!(elevation_deg < 1.0),
            Err(e) => prop_assert!(false, "{e}"),
        }
    }
}
