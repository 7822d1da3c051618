use nalgebra::{Vector2, Vector3};
use opencv::core::{self, Mat, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use trackdrop_geometry::frames::ned_from_body_euler;
use trackdrop_geometry::{CameraModel, Distortion, GimbalJoints, Mount, Pose};

use super::*;

const RED: [u8; 3] = [0, 0, 255];

fn settings(noise_sigma: f64) -> RenderSettings {
    RenderSettings {
        exposure_s: 0.01,
        noise_sigma,
        seed: 11,
    }
}

fn pose(tilt_rad: f64, tilt_rate_rad_s: f64) -> Pose {
    Pose {
        position_ned_m: Vector3::new(0.0, 0.0, -30.0),
        ned_from_body: ned_from_body_euler(0.02, -0.03, 0.4),
        velocity_ned_m_s: Vector3::zeros(),
        body_rates_rad_s: Vector3::zeros(),
        joints: GimbalJoints {
            yaw_rad: 0.1,
            tilt_rad,
        },
        gimbal_roll_rad: 0.0,
        joint_rates_rad_s: (0.0, tilt_rate_rad_s),
    }
}

fn target_patch(centre: Vector3<f64>) -> Patch {
    let half = Vector3::new(0.75, 0.5, 0.0);
    let flip = Vector3::new(0.75, -0.5, 0.0);
    Patch {
        corners_ned_m: [centre + half, centre + flip, centre - half, centre - flip],
        colour_bgr: RED,
    }
}

/// Where the patch's middle is on the optical axis' ground point, for the given pose.
fn aim_point(renderer: &Renderer, pose: &Pose) -> Vector3<f64> {
    let g = &renderer.geolocator;
    let c = &g.camera;
    g.locate(Vector2::new(c.cx_px + 40.0, c.cy_px - 25.0), pose)
        .unwrap()
        .point_ned_m
}

/// Centroid and pixel count of the red blob.
fn red_blob(image: &Mat) -> (Vector2<f64>, f64) {
    let mut mask = Mat::default();
    core::in_range(
        image,
        &Scalar::new(0.0, 0.0, 150.0, 0.0),
        &Scalar::new(90.0, 90.0, 255.0, 0.0),
        &mut mask,
    )
    .unwrap();
    let m = imgproc::moments(&mask, true).unwrap();
    (Vector2::new(m.m10 / m.m00, m.m01 / m.m00), m.m00)
}

fn renderer(camera: CameraModel, noise: f64) -> Renderer {
    Renderer::new(camera, Mount::default(), 0.0, settings(noise)).unwrap()
}

#[test]
fn a_rendered_target_is_found_at_its_projected_pixel() {
    let mut r = renderer(CameraModel::ideal(500.0, 640, 480).unwrap(), 2.0);
    let pose = pose(0.5, 0.0);
    let centre = aim_point(&r, &pose);
    let expected = r.geolocator.pixel_of(&centre, &pose).unwrap();
    let image = r.render(&pose, &[target_patch(centre)], 0).unwrap().clone();
    assert_eq!((image.cols(), image.rows()), (640, 480));
    let (found, area) = red_blob(&image);
    // The footprint's centroid projects close to its centre's projection (perspective moves it
    // by a small fraction of its size: here well under a tenth of a pixel).
    assert!(
        (found - expected).norm() < 0.3,
        "found {found}, projected {expected}"
    );
    // 1.5 m x 1 m at about 35 m: 500^2 * 1.5 / 35^2 * cos(view) ~ 250 px.
    assert!((100.0..400.0).contains(&area), "{area}");
}

#[test]
fn with_distortion_the_target_moves_where_the_lens_model_says() {
    let camera = CameraModel {
        distortion: Distortion::from_opencv(&[-0.28, 0.09, 0.001, -0.0005, -0.012]).unwrap(),
        ..CameraModel::ideal(520.0, 640, 480).unwrap()
    };
    let mut r = renderer(camera, 0.0);
    let pose = pose(0.45, 0.0);
    let g = &r.geolocator;
    // Far off-centre, where this lens moves pixels by tens of pixels.
    let centre = g
        .locate(Vector2::new(560.0, 420.0), &pose)
        .unwrap()
        .point_ned_m;
    let expected = g.pixel_of(&centre, &pose).unwrap();
    let ideal = r.ideal_pixel(&pose, &centre).unwrap();
    assert!((expected - ideal).norm() > 20.0);
    let image = r.render(&pose, &[target_patch(centre)], 0).unwrap().clone();
    let (found, _) = red_blob(&image);
    assert!(
        (found - expected).norm() < 1.0,
        "found {found}, projected {expected}"
    );
}

#[test]
fn the_fixed_point_distortion_map_gives_the_float_maps_pixels() {
    let camera = CameraModel {
        distortion: Distortion::from_opencv(&[-0.28, 0.09, 0.001, -0.0005, -0.012]).unwrap(),
        ..CameraModel::ideal(520.0, 640, 480).unwrap()
    };
    let mut r = renderer(camera, 3.0);
    let pose = pose(0.45, 0.3);
    let image = r.render(&pose, &[], 4).unwrap().clone();
    let float_map = distortion_map(&camera).unwrap();
    let fixed = FixedPointMap::of(&float_map).unwrap();
    let remapped = |map1: &Mat, map2: &Mat| {
        let mut out = Mat::default();
        imgproc::remap(
            &image,
            &mut out,
            map1,
            map2,
            imgproc::INTER_LINEAR,
            core::BORDER_REPLICATE,
            Scalar::default(),
        )
        .unwrap();
        out.data_bytes().unwrap().to_vec()
    };
    // An empty second map: the float map alone, as the renderer used it before.
    let by_float = remapped(&float_map, &Mat::default());
    let by_fixed = remapped(&fixed.pixels, &fixed.fractions);
    let differing = by_float
        .iter()
        .zip(&by_fixed)
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(differing, 0, "of {} bytes", by_float.len());
}

#[test]
fn the_same_scene_and_seed_give_the_same_bytes() {
    let pose = pose(0.5, 0.2);
    let mut a = renderer(CameraModel::ideal(500.0, 640, 480).unwrap(), 3.0);
    let mut b = renderer(CameraModel::ideal(500.0, 640, 480).unwrap(), 3.0);
    let patch = target_patch(aim_point(&a, &pose));
    let first = a
        .render(&pose, &[patch], 7)
        .unwrap()
        .data_bytes()
        .unwrap()
        .to_vec();
    let again = b
        .render(&pose, &[patch], 7)
        .unwrap()
        .data_bytes()
        .unwrap()
        .to_vec();
    assert!(first == again);
    let next = b
        .render(&pose, &[patch], 8)
        .unwrap()
        .data_bytes()
        .unwrap()
        .to_vec();
    assert!(first != next, "each frame has its own noise");
}

#[test]
fn motion_blur_smears_the_target_by_the_image_motion() {
    let camera = CameraModel::ideal(500.0, 640, 480).unwrap();
    let still_pose = pose(0.3, 0.0);
    let mut r = renderer(camera, 0.0);
    let centre = aim_point(&r, &still_pose);
    // The texture shifts all channels alike, so red minus green is one constant on the grass
    // and a linear measure of the target that a blur only spreads: its spread (second moment)
    // grows by the kernel's, L^2 / 12 for a smear of length L. Summed over a window around the
    // target, as the 8-bit rounding of the resampled grass leaves +-1 everywhere else.
    let spread = |image: &Mat, around: Vector2<f64>| {
        let grass =
            f64::from(GroundTexture::BEYOND_BGR[2]) - f64::from(GroundTexture::BEYOND_BGR[1]);
        let (mut m0, mut m1, mut m2) = (0.0, Vector2::zeros(), 0.0);
        for v in (around.y as i32 - 40)..(around.y as i32 + 40) {
            for u in (around.x as i32 - 40)..(around.x as i32 + 40) {
                let p = image.at_2d::<core::Vec3b>(v, u).unwrap();
                let w = f64::from(p[2]) - f64::from(p[1]) - grass;
                let x = Vector2::new(f64::from(u), f64::from(v));
                m0 += w;
                m1 += x * w;
                m2 += x.norm_squared() * w;
            }
        }
        m2 / m0 - (m1 / m0).norm_squared()
    };
    let around = r.geolocator.pixel_of(&centre, &still_pose).unwrap();
    let still = spread(
        &r.render(&still_pose, &[target_patch(centre)], 0)
            .unwrap()
            .clone(),
        around,
    );
    // Tilting at 1 rad/s slides the image by f w T = 500 * 1 * 0.01 = 5 px in the exposure.
    let moving = spread(
        &r.render(&pose(0.3, 1.0), &[target_patch(centre)], 0)
            .unwrap()
            .clone(),
        around,
    );
    let grown = moving - still;
    assert!(
        (25.0 / 12.0 - grown).abs() < 0.6,
        "spread grew by {grown} px^2"
    );
}

#[test]
fn above_the_horizon_is_sky() {
    let mut r = renderer(CameraModel::ideal(500.0, 640, 480).unwrap(), 0.0);
    // Level flight, the camera raised to the horizon: the top half is sky, the bottom ground.
    let level = Pose {
        ned_from_body: ned_from_body_euler(0.0, 0.0, 0.0),
        joints: GimbalJoints {
            yaw_rad: 0.0,
            tilt_rad: std::f64::consts::FRAC_PI_2,
        },
        ..pose(0.0, 0.0)
    };
    let image = r.render(&level, &[], 0).unwrap().clone();
    let pixel = |v: i32| *image.at_2d::<core::Vec3b>(v, 320).unwrap();
    assert_eq!(pixel(100).0, SKY_BGR);
    assert_ne!(pixel(400).0, SKY_BGR);
}

#[test]
fn impossible_poses_are_refused() {
    let mut r = renderer(CameraModel::ideal(500.0, 640, 480).unwrap(), 0.0);
    let mut underground = pose(0.3, 0.0);
    underground.position_ned_m.z = 1.0;
    assert!(matches!(
        r.render(&underground, &[], 0),
        Err(RenderError::BelowGround { .. })
    ));
    let mut broken = pose(0.3, 0.0);
    broken.joints.tilt_rad = f64::NAN;
    assert!(matches!(
        r.render(&broken, &[], 0),
        Err(RenderError::NonFinitePose)
    ));
}
