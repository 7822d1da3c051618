//! The vehicle's topics read by a client with nothing of trackdrop's but the schema the
//! gateway serves: a running SIL under the supervisor, and tests/peers/schema_client.py
//! (eclipse-zenoh from PyPI, a decoder driven by the schema alone) subscribed to everything
//! the vehicle puts on Zenoh. Every routed topic must decode to its last byte.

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
    "camera/thumbnail",
];

#[test]
fn a_client_with_only_the_served_schema_decodes_every_routed_topic_of_a_live_sil() {
    let _serial = serial();
    let vehicle = unique_vehicle("schema");
    let dir = tempfile::tempdir().unwrap();
    let (deploy, zenoh) = sil_deploy(dir.path(), &vehicle, "");
    let _stack = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["run", "--duration-s", "90"])
            .arg(&deploy),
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
}
