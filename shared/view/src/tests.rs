use trackdrop_messages::{BoundedVec, Track, TrackStatus};

use trackdrop_schema::ContainerFormat;

use super::*;

const LAT: f64 = 47.397742;
const LON: f64 = 8.545594;
/// Metres per degree of latitude there, on the WGS84 ellipsoid: its meridian radius of
/// curvature at that latitude, `a (1 - e^2) / (1 - e^2 sin^2 lat)^1.5` = 6,370,064.3 m,
/// computed apart from the geodesy the view uses.
const M_PER_DEG_LAT: f64 = 6_370_064.3 * std::f64::consts::PI / 180.0;

fn uav_at(position_ned_m: [f64; 3]) -> UavState {
    UavState {
        position_ned_m,
        latitude_deg: LAT,
        longitude_deg: LON,
        altitude_amsl_m: 500.0,
        ned_from_body_wxyz: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

fn tracks_with(position_ned_m: [f64; 3], cov_diag: [f64; 3]) -> Tracks {
    let mut cov = [0.0; 9];
    cov[0] = cov_diag[0];
    cov[4] = cov_diag[1];
    cov[8] = cov_diag[2];
    let track = Track {
        id: 3,
        status: TrackStatus::Confirmed,
        position_ned_m,
        position_cov_m2: cov,
        ..Default::default()
    };
    let mut list = BoundedVec::new();
    list.push(track).unwrap();
    Tracks {
        primary_id: 3,
        has_primary: true,
        tracks: list,
        ..Default::default()
    }
}

fn only<'a>(updates: &'a [Update], topic: &str) -> &'a Shown {
    let found: Vec<&Update> = updates.iter().filter(|u| u.topic == topic).collect();
    assert_eq!(found.len(), 1, "{topic}: {updates:?}");
    &found[0].shown
}

fn rotate(q: &Quaternion, v: Vector3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)) * v
}

#[test]
fn the_target_is_placed_on_the_map_from_the_uavs_own_fix_with_its_covariance_east_north_up() {
    let mut view = View::default();
    // The UAV 30 m north of the NED origin; the target 40 m north of it, so 10 m north of the
    // UAV: 10 m of latitude.
    assert!(view
        .take(&tracks_with([40.0, 0.0, 0.0], [1.0, 1.0, 1.0]), 1)
        .is_empty());
    view.take(&uav_at([30.0, 0.0, -20.0]), 1);
    let updates = view.take(&tracks_with([40.0, 0.0, 0.0], [4.0, 1.0, 9.0]), 2);
    let Shown::Location(fix) = only(&updates, TARGET_LOCATION) else {
        panic!()
    };
    let north_m = (fix.latitude - LAT) * M_PER_DEG_LAT;
    assert!((north_m - 10.0).abs() < 0.001, "{north_m}");
    assert!((fix.longitude - LON).abs() < 1e-9);
    // North's variance 4 is the second of east-north-up, down's 9 the third (up).
    assert_eq!(
        fix.position_covariance,
        [1.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 9.0]
    );
    let Shown::Scene(scene) = only(&updates, TARGET_ELLIPSE) else {
        panic!()
    };
    let disc = &scene.entities[0].cylinders[0];
    // 2 sigma each way: 8 m along north, 4 m across.
    let size = disc.size.unwrap();
    assert!(
        (size.x - 8.0).abs() < 1e-9 && (size.y - 4.0).abs() < 1e-9,
        "{size:?}"
    );
    let along = rotate(&disc.pose.unwrap().orientation.unwrap(), Vector3::x());
    assert!(along.y.abs() < 1e-9, "{along}");
    assert_eq!(scene.entities[0].frame_id, "ned");
}

#[test]
fn the_frame_tree_puts_north_on_north_and_the_resting_camera_looking_down() {
    let mut view = View::default();
    let updates = view.take(&uav_at([0.0, 0.0, -20.0]), 5_000_000_123);
    let Shown::Transforms(tf) = only(&updates, TRANSFORMS) else {
        panic!()
    };
    let world_to_ned = &tf.transforms[0];
    assert_eq!(
        (
            world_to_ned.parent_frame_id.as_str(),
            world_to_ned.child_frame_id.as_str()
        ),
        ("world", "ned")
    );
    // NED's north is ENU's y, its down ENU's -z.
    let rotation = world_to_ned.rotation.unwrap();
    assert!((rotate(&rotation, Vector3::x()) - Vector3::y()).norm() < 1e-12);
    assert!((rotate(&rotation, Vector3::z()) + Vector3::z()).norm() < 1e-12);
    let body = &tf.transforms[1];
    assert_eq!(body.translation.unwrap().z, -20.0);
    let stamp = body.timestamp.unwrap();
    assert_eq!((stamp.sec(), stamp.nsec()), (5, 123));
    let camera = view.take(&GimbalState::default(), 6);
    let Shown::Transforms(tf) = only(&camera, TRANSFORMS) else {
        panic!()
    };
    // At rest the optical axis (the camera's z) is the body's down.
    let axis = rotate(&tf.transforms[0].rotation.unwrap(), Vector3::z());
    assert!((axis - Vector3::z()).norm() < 1e-12, "{axis}");
}

#[test]
fn the_impact_and_its_cep_are_drawn_only_once_the_planner_plans() {
    let mut view = View::default();
    view.take(&uav_at([0.0, 0.0, -20.0]), 1);
    let idle = ReleasePlan {
        predicted_impact_ned_m: [f64::NAN; 3],
        ..Default::default()
    };
    assert!(view.take(&idle, 2).is_empty());
    // Approaching with no release point in reach yet: nowhere to draw, not the origin.
    let out_of_reach = ReleasePlan {
        track_id: 3,
        state: PlannerState::Approaching,
        ..idle
    };
    assert!(view.take(&out_of_reach, 2).is_empty());
    let plan = ReleasePlan {
        track_id: 3,
        state: PlannerState::Approaching,
        predicted_impact_ned_m: [5.0, 0.0, 0.0],
        predicted_cep_m: 0.25,
        ..Default::default()
    };
    let updates = view.take(&plan, 3);
    let Shown::Scene(cep) = only(&updates, IMPACT_CEP) else {
        panic!()
    };
    assert_eq!(cep.entities[0].cylinders[0].size.unwrap().x, 0.5);
    assert!(matches!(
        only(&updates, IMPACT_LOCATION),
        Shown::Location(_)
    ));
}

#[test]
fn the_geofence_is_drawn_once_a_second_and_other_messages_draw_nothing() {
    let square = vec![[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]];
    let mut view = View::of(&VehicleSetup {
        geofence_ned_m: square,
        ..Default::default()
    });
    let count = |view: &mut View, t: u64| {
        view.take(&uav_at([0.0; 3]), t)
            .iter()
            .filter(|u| u.topic == GEOFENCE)
            .count()
    };
    assert_eq!(count(&mut view, 0), 1);
    assert_eq!(count(&mut view, 500_000_000), 0);
    assert_eq!(count(&mut view, 1_000_000_000), 1);
    assert!(view
        .take(&trackdrop_messages::Heartbeat::default(), 1)
        .is_empty());
}

#[test]
fn each_message_encodes_under_its_well_known_schema() {
    let mut view = View::default();
    let updates = view.take(&uav_at([0.0; 3]), 1);
    let Shown::Location(fix) = only(&updates, UAV_LOCATION) else {
        panic!()
    };
    let shown = Shown::Location(fix.clone());
    assert_eq!(shown.schema().name, "foxglove.LocationFix");
    assert_eq!(shown.schema().encoding, "protobuf");
    let decoded = <LocationFix as foxglove::Decode>::decode(shown.encode().as_slice()).unwrap();
    assert_eq!(&decoded, fix);
}

#[test]
fn a_thumbnail_is_the_cameras_compressed_image_byte_for_byte() {
    let mut jpeg = BoundedVec::new();
    for b in [0xFF, 0xD8, 0xFF, 0xD9] {
        jpeg.push(b).unwrap();
    }
    let thumbnail = trackdrop_messages::CameraThumbnail {
        jpeg,
        ..Default::default()
    };
    let updates = View::default().take(&thumbnail, 1);
    let Shown::Image(image) = only(&updates, CAMERA_IMAGE) else {
        panic!()
    };
    assert_eq!(image.data.as_ref(), [0xFF, 0xD8, 0xFF, 0xD9]);
    assert_eq!(
        (image.format.as_str(), image.frame_id.as_str()),
        ("jpeg", "camera")
    );
}

#[test]
fn a_log_line_is_a_foxglove_log_of_its_service_at_its_level() {
    let mut line = trackdrop_messages::LogLine {
        level: trackdrop_messages::LogLevel::Warn,
        message: trackdrop_messages::FixedStr::truncated("degraded: no gimbal"),
        target: trackdrop_messages::FixedStr::truncated("trackdrop_gimbal"),
        ..Default::default()
    };
    line.header.source = trackdrop_messages::Name::truncated("gimbal");
    let updates = View::default().take(&line, 1);
    let Shown::Log(log) = only(&updates, LOG) else {
        panic!()
    };
    assert_eq!(
        (
            log.level,
            log.name.as_str(),
            log.message.as_str(),
            log.file.as_str()
        ),
        (3, "gimbal", "degraded: no gimbal", "trackdrop_gimbal")
    );
}

/// Every string of a layout's panel configs that names a topic, or a message path on one.
fn layout_topics(layout: &serde_json::Value) -> Vec<String> {
    let mut found = Vec::new();
    for panel in layout["configById"].as_object().unwrap().values() {
        for key in ["followTopic", "topicToRender", "topicPath"] {
            found.extend(panel[key].as_str().map(str::to_owned));
        }
        let image = &panel["imageMode"];
        for key in ["imageTopic", "calibrationTopic"] {
            found.extend(image[key].as_str().map(str::to_owned));
        }
        if let Some(annotations) = image["annotations"].as_object() {
            found.extend(annotations.keys().cloned());
        }
        if let Some(topics) = panel["topics"].as_object() {
            found.extend(topics.keys().cloned());
        }
        for path in panel["paths"].as_array().into_iter().flatten() {
            found.extend(path["value"].as_str().map(str::to_owned));
        }
    }
    found
}

#[test]
fn the_deploys_foxglove_layouts_name_only_topics_and_fields_that_exist() {
    let schema = trackdrop_schema::Schema::traced().unwrap();
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/foxglove");
    for (file, prefix) in [("flight-log.json", ""), ("live-uav1.json", "/uav1/")] {
        let text = std::fs::read_to_string(format!("{dir}/{file}")).unwrap();
        let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
        let named = layout_topics(&layout);
        assert!(named.len() >= 10, "{file}: {named:?}");
        for name in named {
            let unprefixed = name
                .strip_prefix(prefix)
                .unwrap_or_else(|| panic!("{file}: {name} is not under {prefix}"));
            let (topic, field) = match unprefixed.split_once('.') {
                Some((topic, field)) => (topic, Some(field)),
                None => (unprefixed, None),
            };
            // The full frames are in the log only; live has the thumbnails.
            let image = topic == "camera/image" && prefix.is_empty();
            let known = TOPICS.contains(&topic) || schema.topics.contains_key(topic) || image;
            assert!(known, "{file}: no topic {topic}");
            if let Some(field) = field {
                let ContainerFormat::Struct(fields) = &schema.types[&schema.topics[topic]] else {
                    panic!("{topic}")
                };
                assert!(
                    fields.iter().any(|f| f.name == field),
                    "{file}: {topic} has no field {field}"
                );
            }
        }
    }
}

#[test]
fn the_camera_sits_on_its_mount_and_its_intrinsics_go_out_once_a_second() {
    use trackdrop_geometry::{CameraModel, Mount};
    let camera = CameraModel::ideal(500.0, 640, 480).unwrap();
    let mount = Mount {
        lever_arm_in_body_m: Vector3::new(0.1, 0.0, 0.05),
        ..Default::default()
    };
    let mut view = View::of(&VehicleSetup {
        camera: Some(camera),
        mount,
        ..Default::default()
    });
    let first = view.take(&GimbalState::default(), 0);
    let Shown::Calibration(calibration) = only(&first, CAMERA_CALIBRATION) else {
        panic!()
    };
    assert_eq!(
        calibration.k,
        [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    );
    assert_eq!((calibration.width, calibration.height), (640, 480));
    assert_eq!(calibration.frame_id, "camera");
    let Shown::Transforms(tf) = only(&first, TRANSFORMS) else {
        panic!()
    };
    assert_eq!(tf.transforms[0].translation.unwrap().x, 0.1);
    let soon = view.take(&GimbalState::default(), 400_000_000);
    assert!(
        soon.iter().all(|u| u.topic != CAMERA_CALIBRATION),
        "{soon:?}"
    );
    assert_eq!(
        view.take(&GimbalState::default(), 1_000_000_000)
            .iter()
            .filter(|u| u.topic == CAMERA_CALIBRATION)
            .count(),
        1
    );
}

#[test]
fn detections_are_boxes_on_their_frame_at_its_capture_time() {
    let mut detections = trackdrop_messages::Detections::default();
    detections.header.stamp_ns = 12_500_000_000;
    assert!(View::default().take(&detections, 99).is_empty());
    detections
        .detections
        .push(trackdrop_messages::Detection {
            min_px: [100.0, 50.0],
            max_px: [140.0, 70.0],
            confidence: 0.9,
            ..Default::default()
        })
        .unwrap();
    let updates = View::default().take(&detections, 99);
    let Shown::Annotations(a) = only(&updates, DETECTIONS) else {
        panic!()
    };
    let corners: Vec<(f64, f64)> = a.points[0].points.iter().map(|p| (p.x, p.y)).collect();
    assert_eq!(
        corners,
        [(100.0, 50.0), (140.0, 50.0), (140.0, 70.0), (100.0, 70.0)]
    );
    let stamp = a.points[0].timestamp.unwrap();
    assert_eq!((stamp.sec(), stamp.nsec()), (12, 500_000_000));
    assert_eq!(a.texts[0].text, "0.90");
    // Once the view shows half-size thumbnails of 640x480 frames, the boxes are halved too.
    detections.image_width_px = 640;
    detections.image_height_px = 480;
    let mut live = View::default();
    let thumbnail = trackdrop_messages::CameraThumbnail {
        width_px: 320,
        height_px: 240,
        ..Default::default()
    };
    live.take(&thumbnail, 1);
    let updates = live.take(&detections, 2);
    let Shown::Annotations(a) = only(&updates, DETECTIONS) else {
        panic!()
    };
    assert_eq!(
        (a.points[0].points[2].x, a.points[0].points[2].y),
        (70.0, 35.0)
    );
}

#[test]
fn a_served_setup_gives_the_view_its_geofence_and_camera() {
    let setup = VehicleSetup {
        geofence_ned_m: vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]],
        camera: Some(trackdrop_geometry::CameraModel::ideal(400.0, 320, 240).unwrap()),
        mount: trackdrop_geometry::Mount::default(),
    };
    // As the gateway serves it and the ground reads it.
    let json = serde_json::to_string(&setup).unwrap();
    let mut view = View::of(&serde_json::from_str(&json).unwrap());
    assert_eq!(
        only(&view.take(&uav_at([0.0; 3]), 1), GEOFENCE)
            .schema()
            .name,
        "foxglove.SceneUpdate"
    );
    let Shown::Calibration(c) =
        only(&view.take(&GimbalState::default(), 1), CAMERA_CALIBRATION).clone()
    else {
        panic!()
    };
    assert_eq!((c.width, c.k[0]), (320, 400.0));
}
