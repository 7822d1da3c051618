use nalgebra::{Vector2, Vector3};
use opencv::core::{Mat, Scalar, CV_8UC1};
use trackdrop_geometry::frames::ned_from_body_euler;
use trackdrop_geometry::{CameraModel, GimbalJoints, Mount, Pose};
use trackdrop_render::{Patch, RenderSettings, Renderer};

use super::*;

fn pose() -> Pose {
    Pose {
        position_ned_m: Vector3::new(-20.0, 3.0, -20.0),
        ned_from_body: ned_from_body_euler(0.01, -0.02, 0.1),
        velocity_ned_m_s: Vector3::zeros(),
        body_rates_rad_s: Vector3::zeros(),
        joints: GimbalJoints {
            yaw_rad: -0.2,
            tilt_rad: 0.75,
        },
        gimbal_roll_rad: 0.0,
        joint_rates_rad_s: (0.0, 0.0),
    }
}

fn footprint(centre: Vector3<f64>, bgr: [u8; 3]) -> Patch {
    let (a, b) = (Vector3::new(0.75, 0.5, 0.0), Vector3::new(0.75, -0.5, 0.0));
    Patch {
        corners_ned_m: [centre + a, centre + b, centre - a, centre - b],
        colour_bgr: bgr,
    }
}

/// The simulator's renderer, an independent image source, with the target and a teal
/// distractor in view.
#[test]
fn the_red_target_is_found_where_it_projects_and_the_distractor_is_not() {
    let camera = CameraModel::ideal(500.0, 640, 480).unwrap();
    let mut renderer = Renderer::new(
        camera,
        Mount::default(),
        0.0,
        RenderSettings {
            exposure_s: 0.008,
            noise_sigma: 3.0,
            seed: 3,
        },
    )
    .unwrap();
    let geolocator = trackdrop_geometry::Geolocator {
        camera,
        mount: Mount::default(),
        ground: trackdrop_geometry::ground::Ground::Flat { down_m: 0.0 },
        horizon_margin_rad: 0.01,
    };
    let target = geolocator
        .locate(Vector2::new(300.0, 260.0), &pose())
        .unwrap()
        .point_ned_m;
    let other = geolocator
        .locate(Vector2::new(500.0, 120.0), &pose())
        .unwrap()
        .point_ned_m;
    let image = renderer
        .render(
            &pose(),
            &[
                footprint(target, [30, 30, 220]),
                footprint(other, [200, 180, 40]),
            ],
            0,
        )
        .unwrap()
        .clone();
    let blobs = ColourDetector::default().detect(&image).unwrap();
    assert_eq!(blobs.len(), 1, "{blobs:?}");
    let found = Vector2::new(
        f64::from(blobs[0].centre_px[0]),
        f64::from(blobs[0].centre_px[1]),
    );
    let expected = geolocator.pixel_of(&target, &pose()).unwrap();
    assert!(
        (found - expected).norm() < 0.5,
        "found {found}, projected {expected}"
    );
    assert!(blobs[0].confidence > 0.5);
    let [x0, y0] = blobs[0].min_px;
    let [x1, y1] = blobs[0].max_px;
    assert!(
        x0 < found.x as f32 && found.x as f32 <= x1 && y0 < found.y as f32 && found.y as f32 <= y1
    );
}

#[test]
fn grey_images_and_specks_give_nothing_and_a_wrong_image_type_is_an_error() {
    let detector = ColourDetector::default();
    let grey = Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(128.0)).unwrap();
    assert!(detector.detect(&grey).unwrap().is_empty());
    let mut speck = grey.clone();
    *speck.at_2d_mut::<opencv::core::Vec3b>(10, 10).unwrap() = [0, 0, 255].into();
    assert!(
        detector.detect(&speck).unwrap().is_empty(),
        "one red pixel is noise"
    );
    let mono = Mat::new_rows_cols_with_default(48, 64, CV_8UC1, Scalar::all(0.0)).unwrap();
    assert!(matches!(
        detector.detect(&mono),
        Err(DetectError::NotBgr(_))
    ));
}

#[test]
fn bad_thresholds_are_refused() {
    let mut d = ColourDetector::default();
    d.ranges[0].low[0] = 20;
    assert!(d.validate().is_err());
    assert!(ColourDetector {
        ranges: vec![],
        ..Default::default()
    }
    .validate()
    .is_err());
    ColourDetector::default().validate().unwrap();
}
