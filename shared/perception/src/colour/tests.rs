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

/// The simulator's renderer on a level mount, with an 8 ms exposure.
fn simulator_renderer(camera: CameraModel, noise_sigma: f64, seed: u64) -> Renderer {
    let settings = RenderSettings {
        exposure_s: 0.008,
        noise_sigma,
        seed,
    };
    Renderer::new(camera, Mount::default(), 0.0, settings).unwrap()
}

/// The simulator's renderer, an independent image source, with the target and a teal
/// distractor in view.
#[test]
fn the_red_target_is_found_where_it_projects_and_the_distractor_is_not() {
    let camera = CameraModel::ideal(500.0, 640, 480).unwrap();
    let mut renderer = simulator_renderer(camera, 3.0, 3);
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

/// Every component of the whole frame's opened mask, by OpenCV alone: (left, top, width,
/// height, area, centroid), in label order.
fn whole_frame_components(detector: &ColourDetector, bgr: &Mat) -> Vec<[f64; 7]> {
    let mask = detector.mask(bgr).unwrap();
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_RECT,
        Size::new(detector.open_px, detector.open_px),
        Point::new(-1, -1),
    )
    .unwrap();
    let mut opened = Mat::default();
    imgproc::morphology_ex(
        &mask,
        &mut opened,
        imgproc::MORPH_OPEN,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value().unwrap(),
    )
    .unwrap();
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let count = imgproc::connected_components_with_stats(
        &opened,
        &mut labels,
        &mut stats,
        &mut centroids,
        8,
        CV_32S,
    )
    .unwrap();
    (1..count)
        .map(|l| {
            let s = |f: i32| f64::from(*stats.at_2d::<i32>(l, f).unwrap());
            let c = |i: i32| *centroids.at_2d::<f64>(l, i).unwrap();
            [s(0), s(1), s(2), s(3), s(4), c(0), c(1)]
        })
        .collect()
}

#[test]
fn the_blobs_are_those_of_the_whole_frame_wherever_they_are() {
    let detector = ColourDetector::default();
    let red = Scalar::new(30.0, 30.0, 220.0, 0.0);
    let mut image =
        Mat::new_rows_cols_with_default(480, 640, CV_8UC3, Scalar::new(90.0, 120.0, 80.0, 0.0))
            .unwrap();
    // Blobs apart, one on the frame's corner, one on its bottom edge, a speck the opening
    // removes, and a ragged one the opening splits.
    for (x, y, w, h) in [
        (100, 80, 30, 20),
        (0, 0, 12, 9),
        (600, 470, 40, 10),
        (300, 200, 2, 2),
        (400, 300, 25, 4),
        (400, 304, 4, 20),
        (430, 300, 3, 3),
    ] {
        imgproc::rectangle(
            &mut image,
            core::Rect::new(x, y, w, h),
            red,
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
    }
    let mut expected: Vec<[f64; 7]> = whole_frame_components(&detector, &image)
        .into_iter()
        .filter(|c| c[4] as f32 >= detector.min_area_px)
        .collect();
    expected.sort_by(|a, b| b[4].total_cmp(&a[4]));
    let found = detector.detect(&image).unwrap();
    assert!(expected.len() >= 4, "{expected:?}");
    assert_eq!(found.len(), expected.len(), "{found:?} {expected:?}");
    for (blob, c) in found.iter().zip(&expected) {
        assert_eq!(blob.min_px, [c[0] as f32 - 0.5, c[1] as f32 - 0.5]);
        assert_eq!(
            blob.max_px,
            [(c[0] + c[2]) as f32 - 0.5, (c[1] + c[3]) as f32 - 0.5]
        );
        assert_eq!(blob.area_px, c[4] as f32);
        assert_eq!(blob.centre_px, [c[5] as f32, c[6] as f32]);
    }
}

/// What `Renderer::render_regions` rests on: the simulator's bare ground, sky and sensor noise
/// are never the default detector's red, whatever the field's seed and the view.
#[test]
fn the_simulators_bare_ground_and_sky_hold_nothing_red() {
    let camera = CameraModel::ideal(500.0, 640, 480).unwrap();
    let detector = ColourDetector::default();
    for seed in [1, 20, 77, 1234, 99_999] {
        let mut renderer = simulator_renderer(camera, 6.0, seed);
        // Steep down, and shallow enough for the sky to show.
        for (tilt_rad, frame) in [(1.2, 0), (0.6, 1), (0.15, 2)] {
            let mut view = pose();
            view.joints.tilt_rad = tilt_rad;
            let image = renderer.render(&view, &[], frame).unwrap().clone();
            let mask = detector.mask(&image).unwrap();
            assert_eq!(
                opencv::core::count_non_zero(&mask).unwrap(),
                0,
                "seed {seed}, tilt {tilt_rad}"
            );
        }
    }
}
