use trackdrop_geometry::frames::ned_from_body_euler;
use trackdrop_messages::{BoundedVec, Detection};

use super::*;

/// A platform flying north at 4 m/s, pitching and panning smoothly.
fn truth(t: f64) -> Pose {
    Pose {
        position_ned_m: Vector3::new(-30.0 + 4.0 * t, 2.0, -25.0),
        ned_from_body: ned_from_body_euler(0.01, -0.05 + 0.02 * t.sin(), 0.3),
        velocity_ned_m_s: Vector3::new(4.0, 0.0, 0.0),
        body_rates_rad_s: Vector3::new(0.0, 0.02 * t.cos(), 0.0),
        joints: GimbalJoints {
            yaw_rad: -0.3 + 0.1 * t,
            tilt_rad: 0.6 + 0.05 * t,
        },
        gimbal_roll_rad: 0.0,
        joint_rates_rad_s: (0.1, 0.05),
    }
}

fn feed(locator: &mut Locator, from_s: f64, to_s: f64) {
    let mut t = from_s;
    while t <= to_s + 1e-9 {
        let p = truth(t);
        let q = p.ned_from_body;
        let mut uav = UavState {
            position_ned_m: p.position_ned_m.into(),
            velocity_ned_m_s: p.velocity_ned_m_s.into(),
            ned_from_body_wxyz: [q.w, q.i, q.j, q.k],
            body_rates_rad_s: p.body_rates_rad_s.into(),
            latitude_deg: 47.0,
            longitude_deg: 8.0,
            altitude_amsl_m: 500.0,
            ..Default::default()
        };
        uav.header.stamp_ns = (t * 1e9) as u64;
        locator.add_uav(&uav, uav.header.stamp_ns).unwrap();
        let mut g = GimbalState {
            yaw_rad: p.joints.yaw_rad,
            tilt_rad: p.joints.tilt_rad,
            yaw_rate_rad_s: 0.1,
            tilt_rate_rad_s: 0.05,
            ..Default::default()
        };
        g.header.stamp_ns = (t * 1e9) as u64;
        locator.add_gimbal(&g, g.header.stamp_ns).unwrap();
        t += 0.02;
    }
}

fn frame_at(t: f64, pixel: Vector2<f64>) -> Detections {
    let mut detections = BoundedVec::default();
    detections
        .push(Detection {
            centre_px: [pixel.x as f32, pixel.y as f32],
            confidence: 0.9,
            ..Default::default()
        })
        .unwrap();
    let mut d = Detections {
        frame_seq: 4,
        detections,
        ..Default::default()
    };
    d.header.stamp_ns = (t * 1e9) as u64;
    d
}

#[test]
fn a_pixel_is_cast_with_the_pose_at_its_capture_time() {
    let mut locator = Locator::new(&LocateConfig::default(), trackdrop_config::read_text).unwrap();
    feed(&mut locator, 0.0, 2.0);
    // A frame exposed between two state samples.
    let t = 1.013;
    let ground = Vector3::new(-18.0, -4.0, 0.0);
    let pixel = locator.geolocator.pixel_of(&ground, &truth(t)).unwrap();
    locator.add_detections(frame_at(t, pixel), 0);
    let out = locator.ready(0);
    let observations = out.into_iter().next().unwrap().unwrap();
    let o = observations[0];
    let found = Vector3::from(o.point_ned_m);
    // Linear interpolation over 20 ms of a smooth motion: millimetres.
    assert!((found - ground).norm() < 0.01, "{found} vs {ground}");
    assert_eq!((o.header.stamp_ns, o.frame_seq), ((t * 1e9) as u64, 4));
    assert!((o.features.height_m - 25.0).abs() < 1e-6);
    assert!((o.features.ground_speed_m_s - 4.0).abs() < 1e-6);
    // The home was derived from the first state's fix: the point's WGS84 goes back to NED.
    let back = locator.home.unwrap().to_ned(&Wgs84 {
        latitude_deg: o.latitude_deg,
        longitude_deg: o.longitude_deg,
        altitude_m: o.altitude_amsl_m,
    });
    assert!((back - found).norm() < 1e-3);
}

#[test]
fn a_frame_ahead_of_the_states_waits_and_one_left_behind_is_dropped() {
    // A short history: 0.3 s at up to 100 Hz.
    let config = LocateConfig {
        history_s: 0.3,
        ..Default::default()
    };
    let mut locator = Locator::new(&config, trackdrop_config::read_text).unwrap();
    feed(&mut locator, 0.0, 1.0);
    let pixel = Vector2::new(320.0, 240.0);
    locator.add_detections(frame_at(1.05, pixel), 1_000);
    assert!(locator.ready(1_000).is_empty(), "waits for the states");
    feed(&mut locator, 1.02, 1.1);
    let out = locator.ready(2_000);
    assert!(matches!(out.as_slice(), [Ok(o)] if o.len() == 1));
    // Nothing comes to cover this one: given up after max_wait_s.
    locator.add_detections(frame_at(5.0, pixel), 10_000);
    assert!(locator.ready(10_000 + 100_000_000).is_empty());
    let out = locator.ready(10_000 + 300_000_000);
    assert!(matches!(out.as_slice(), [Err(LocateError::Stale)]));
    // Older than the history: an error at once.
    locator.add_detections(frame_at(0.1, pixel), 0);
    assert!(matches!(
        locator.ready(0).as_slice(),
        [Err(LocateError::NoPose(_))]
    ));
}

#[test]
fn hostile_states_are_refused_before_they_reach_the_history_or_the_home() {
    let mut locator = Locator::new(&LocateConfig::default(), trackdrop_config::read_text).unwrap();
    let now = 10_000_000_000;
    let good = |stamp_ns: u64| {
        let mut s = UavState {
            position_ned_m: [0.0, 0.0, -20.0],
            ned_from_body_wxyz: [1.0, 0.0, 0.0, 0.0],
            latitude_deg: 47.0,
            longitude_deg: 8.0,
            altitude_amsl_m: 500.0,
            ..Default::default()
        };
        s.header.stamp_ns = stamp_ns;
        s
    };
    let nan = UavState {
        position_ned_m: [f64::NAN, 0.0, -20.0],
        ..good(now)
    };
    assert!(matches!(
        locator.add_uav(&nan, now),
        Err(StateRejected::NotFinite)
    ));
    assert!(locator.home.is_none(), "a NaN state never sets the home");
    let zero = UavState {
        ned_from_body_wxyz: [0.0; 4],
        ..good(now)
    };
    assert!(matches!(
        locator.add_uav(&zero, now),
        Err(StateRejected::NotARotation(_))
    ));
    // A day ahead: refused, so the states that follow still get in.
    let future = good(now + 86_400_000_000_000);
    assert!(matches!(
        locator.add_uav(&future, now),
        Err(StateRejected::FromTheFuture { .. })
    ));
    locator.add_uav(&good(now), now).unwrap();
    locator
        .add_uav(&good(now + 20_000_000), now + 20_000_000)
        .unwrap();
    assert!(locator.home.is_some());
    let mut g = GimbalState {
        tilt_rad: f64::INFINITY,
        ..Default::default()
    };
    g.header.stamp_ns = now;
    assert!(matches!(
        locator.add_gimbal(&g, now),
        Err(StateRejected::NotFinite)
    ));
}
