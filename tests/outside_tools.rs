//! A running SIL as the tools its users already run see it, none of them knowing trackdrop but
//! by what it publishes: live, tests/peers/schema_client.py (eclipse-zenoh from PyPI, a decoder
//! driven by the schema the gateway serves) subscribed to everything the vehicle puts on Zenoh,
//! where every routed topic must decode to its last byte, and a pymavlink GCS on the
//! simulator's UDP side (tests/peers/gcs_listen.py, where QGroundControl listens), which must see
//! the bridge's CAMERA_TRACKING_GEO_STATUS routed to it as ArduPilot routes; then the recorder's
//! flight log, read by tests/peers/mcap_check.py (the mcap package, jsonschema and protobuf from
//! PyPI), where every channel must have a schema that says something and every message must
//! validate. The engagement runs as the main job's (scripts/sil.sh) does, authorized from the
//! ground by `trackdrop authorize` until the payload lands, so that the log is a main job's: its
//! release and its predicted impact too.

use std::process::{Command, Stdio};

use crate::common::*;

/// What the SIL puts on Zenoh steadily without an operator: the gateway's routes to the ground
/// (deploy/sil/gateway.toml) but the ticker's pong (no ticker in this deploy), the supervisor's
/// health and the thumbnails. The supervisor's events come only on a change (its start is over
/// before the client subscribes); any sample of them, as of every other key, must decode too.
const TOPICS: &[&str] = &[
    "system/heartbeat",
    "autopilot/uav_state",
    "autopilot/gimbal_state",
    "autopilot/vehicle_status",
    "autopilot/payload",
    "fusion/tracks",
    "planner/release_plan",
    "sim/truth",
    "system/health",
    "system/log",
    "camera/thumbnail",
];

#[test]
fn a_live_sil_and_its_flight_log_are_read_by_outside_tools_with_nothing_but_what_it_publishes() {
    let _serial = serial();
    let vehicle = unique_vehicle("schema");
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let recorder = dir.path().join("recorder.toml");
    std::fs::write(
        &recorder,
        format!("dir = \"{}\"\nflush_s = 0.2\n", logs.display()),
    )
    .unwrap();
    let recorder_service = format!(
        "[[service]]\nname = \"recorder\"\nbinary = \"trackdrop-recorder\"\nrestart = \"always\"\nconfig = \"{}\"\n",
        recorder.display()
    );
    let (deploy, zenoh) = sil_deploy(dir.path(), &vehicle, &recorder_service);
    // The simulator's UDP side, as ArduPilot SITL's goes to a GCS on 14550.
    let gcs_port = free_port();
    let sim = dir.path().join("sim.toml");
    let sim_config = std::fs::read_to_string(&sim).unwrap();
    std::fs::write(
        &sim,
        sim_config.replace(
            "udp_send = \"\"",
            &format!("udp_send = \"127.0.0.1:{gcs_port}\""),
        ),
    )
    .unwrap();
    let gcs = Command::new(python())
        .arg(peer_script("gcs_listen.py"))
        .arg(gcs_port.to_string())
        .arg("80")
        // An active track's (CAMERA_TRACKING_STATUS_FLAGS_ACTIVE), not the idle ones before it.
        .args(["HEARTBEAT", "CAMERA_TRACKING_GEO_STATUS:tracking_status=1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut stack = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["run", "--duration-s", "120"])
            .arg(&deploy),
    );
    // The operator of the main job: authorizes the confirmed track, and follows it to the drop.
    let mut operator = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["authorize", "--track", "auto", "--wait-impact", "--follow"])
            .args(["--timeout-s", "100", "--key"])
            .arg(demo_operator_key())
            .args(["--connect", &format!("tcp/127.0.0.1:{zenoh}")])
            .args(["--vehicle", &vehicle])
            .stdout(Stdio::piped()),
    );
    let client = Command::new(python())
        .arg(peer_script("schema_client.py"))
        .arg(format!("tcp/127.0.0.1:{zenoh}"))
        .arg(&vehicle)
        .arg("80")
        .args(TOPICS)
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&client.stdout);
    assert!(client.status.success(), "the schema client failed: {out}");
    let summary = out.lines().last().unwrap_or_default();
    assert!(summary.contains("failed 0, missing []"), "{summary}");
    let decoded: Vec<serde_json::Value> = out
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let on = |topic: &str| {
        decoded
            .iter()
            .find(|d| d["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} not decoded: {out}"))["message"]
            .clone()
    };
    for topic in TOPICS {
        assert!(on(topic)["header"]["source"].is_string(), "{topic}");
    }
    // Values a guess at the widths would get wrong: the enums by name, the arrays whole.
    assert_eq!(on("fusion/tracks")["header"]["source"], "fusion");
    let plan = on("planner/release_plan");
    let states = ["Idle", "Approaching", "Armed", "Released", "Refused"];
    assert!(states.iter().any(|s| plan["state"] == *s), "{plan}");
    assert!(plan["refusal"].is_string(), "{plan}");
    let uav = on("autopilot/uav_state");
    assert_eq!(uav["position_ned_m"].as_array().unwrap().len(), 3, "{uav}");
    let height = uav["height_above_ground_m"].as_f64().unwrap();
    assert!((10.0..40.0).contains(&height), "{uav}");
    let status = on("autopilot/vehicle_status");
    assert_eq!(status["autopilot"], "ArduCopter", "{status}");
    let health = on("system/health");
    assert!(
        health["services"].as_array().unwrap().len() >= 8,
        "{health}"
    );
    let thumbnail = on("camera/thumbnail");
    assert_eq!(thumbnail["width_px"], 320, "{thumbnail}");

    // The GCS saw the vehicle, and the target the bridge sent it, routed past the autopilot.
    let gcs = gcs.wait_with_output().unwrap();
    let seen = String::from_utf8_lossy(&gcs.stdout);
    assert!(
        gcs.status.success(),
        "the GCS did not see the target: {seen}"
    );
    let geo: serde_json::Value = seen
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|m| m["mavpackettype"] == "CAMERA_TRACKING_GEO_STATUS")
        .unwrap();
    let lat_deg = geo["lat"].as_f64().unwrap() * 1e-7;
    assert!((-90.0..=90.0).contains(&lat_deg) && lat_deg != 0.0, "{geo}");
    // From the bridge (the companion's component), not from the simulated autopilot.
    assert_ne!(geo["src"][1], 1, "{geo}");

    // The drop, as the ground saw it.
    let landed = operator.wait_exit(std::time::Duration::from_secs(110));
    let mut seen = String::new();
    std::io::Read::read_to_string(operator.child.stdout.as_mut().unwrap(), &mut seen).unwrap();
    assert!(landed.is_some_and(|s| s.success()), "no drop: {seen}");
    assert!(seen.contains("MISS DISTANCE"), "{seen}");

    // Stopped as an operator stops it, so that the recorder closes its log.
    stack.signal(libc::SIGTERM);
    assert!(stack.wait_exit(GIVE_UP).is_some(), "the stack did not stop");
    let log = std::fs::read_dir(&logs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("a flight log");
    let (valid, summary) = peer_summary("mcap_check.py", [&log]);
    assert!(valid, "{summary:#}");
    let channels = &summary["channels"];
    for topic in [
        "autopilot/uav_state",
        "fusion/tracks",
        "planner/release_plan",
        "planner/release_command",
        "camera/frame",
    ] {
        assert!(
            channels[topic]["messages"].as_u64() > Some(0),
            "{topic}: {summary:#}"
        );
        assert_eq!(channels[topic]["encoding"], "json", "{topic}");
    }
    // Foxglove's well-known channels beside them: the map's UAV, the frame tree, the scene.
    for topic in [
        "foxglove/uav",
        "foxglove/target",
        "foxglove/impact",
        "foxglove/tf",
        "foxglove/target_ellipse",
        "foxglove/impact_cep",
        "foxglove/geofence",
        "foxglove/camera_calibration",
        "foxglove/detections",
        "foxglove/log",
    ] {
        assert_eq!(
            channels[topic]["encoding"], "protobuf",
            "{topic}: {summary:#}"
        );
        assert!(channels[topic]["messages"].as_u64() > Some(0), "{topic}");
    }
    assert_eq!(channels["foxglove/uav"]["schema"], "foxglove.LocationFix");
    assert_eq!(
        channels["foxglove/impact"]["schema"],
        "foxglove.LocationFix"
    );
    assert_eq!(
        channels["foxglove/impact_cep"]["schema"],
        "foxglove.SceneUpdate"
    );
    assert_eq!(
        channels["foxglove/tf"]["schema"],
        "foxglove.FrameTransforms"
    );
    // What flew: the build, the deploy, each service's config and the scenario it played.
    let metadata = &summary["metadata"];
    assert!(
        metadata["trackdrop.deploy"]["toml"]
            .as_str()
            .is_some_and(|t| t.contains(&vehicle)),
        "{metadata:#}"
    );
    assert!(
        metadata["trackdrop.config.planner"]["toml"]
            .as_str()
            .is_some_and(|t| t.contains("hit_radius_m")),
        "{metadata:#}"
    );
    assert!(
        metadata["trackdrop.scenario"]["path"]
            .as_str()
            .is_some_and(|p| p.ends_with("drop-20m.toml")),
        "{metadata:#}"
    );
    assert_ne!(metadata["trackdrop.build"]["revision"], "", "{metadata:#}");
    assert!(
        metadata["trackdrop.schema"]["json"]
            .as_str()
            .is_some_and(|s| s.contains(r#""encoding": "trackdrop/bincode""#)),
        "{summary:#}"
    );
}
