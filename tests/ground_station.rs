//! The ground station against a running SIL: the whole stack under the supervisor (its own
//! vehicle and Zenoh port), `trackdrop ground` connected to it, and headless Chromium driven by
//! Selenium (tests/peers/dashboard_check.py) on the page. Live data must appear, and the
//! Authorize click must reach the vehicle's bus as a command the planner's own check accepts.
//! Beside the page, Foxglove live: a client written from the Foxglove WebSocket protocol's
//! specification (tests/peers/foxglove_client.py, `websockets` from PyPI) must be offered the
//! vehicle's channels and decode messages of each kind with the advertised schemas.

use std::process::{Command, Stdio};

use crate::common::*;
use trackdrop_authorization::{Authorizer, OperatorKey};
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, OperatorAction};

/// The demo key's public half, as deploy/sil/planner.toml lists it.
const DEMO_PUBLIC_KEY: &str = "66ce1f8b190d91f6eb0425e5c797f48241cd7f9c2d012635ceb3148158171c6b";

#[test]
fn the_dashboard_shows_the_live_engagement_and_its_authorize_reaches_the_planner() {
    let _serial = serial();
    let vehicle = unique_vehicle("ground");
    let dir = tempfile::tempdir().unwrap();
    let http = free_port();
    let foxglove = free_port();
    let (deploy, zenoh) = sil_deploy(dir.path(), &vehicle, "");
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut commands = bus.subscriber(topics::OPERATOR_COMMAND).unwrap();
    let _stack = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["run", "--duration-s", "90"])
            .arg(&deploy),
    );
    let _station = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["ground", "--vehicle", &vehicle])
            .args(["--connect", &format!("tcp/127.0.0.1:{zenoh}")])
            .args(["--listen", &format!("127.0.0.1:{http}")])
            .args(["--foxglove", &format!("127.0.0.1:{foxglove}")])
            .arg("--key")
            .arg(demo_operator_key()),
    );
    let screenshot = dir.path().join("dashboard.png");
    let page = Command::new(python())
        .arg(peer_script("dashboard_check.py"))
        .arg(format!("http://127.0.0.1:{http}/"))
        .arg(&screenshot)
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&page.stdout);
    assert!(page.status.success(), "the page check failed: {out}");
    let summary: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a summary")).unwrap();
    assert_eq!(summary["link"], "live", "{summary}");
    assert!(
        summary["target"].as_str().unwrap().contains("Confirmed"),
        "{summary}"
    );
    assert_eq!(
        summary["services"], 8,
        "the health table lists every service: {summary}"
    );
    assert_eq!(summary["drawn"]["uav"], 1, "{summary}");
    assert_eq!(
        summary["thumbnail"],
        serde_json::json!([320, 240]),
        "{summary}"
    );
    assert_eq!(summary["drawn"]["target"], 1, "{summary}");
    assert!(std::fs::metadata(&screenshot).unwrap().len() > 10_000);

    // Foxglove live, while the engagement goes on: each kind of channel, decoded by its schema.
    let prefix = format!("/{vehicle}");
    let wanted = [
        "autopilot/uav_state",
        "system/health",
        "foxglove/uav",
        "foxglove/target",
        "foxglove/tf",
        "foxglove/target_ellipse",
        "foxglove/camera",
        "foxglove/log",
        "foxglove/detections",
        "foxglove/geofence",
        "foxglove/camera_calibration",
    ]
    .map(|t| format!("{prefix}/{t}"));
    let url = format!("ws://127.0.0.1:{foxglove}");
    let args = [url.as_str(), "30"]
        .into_iter()
        .chain(wanted.iter().map(String::as_str));
    let (decoded_all, live) = peer_summary("foxglove_client.py", args);
    assert!(decoded_all, "{live:#}");
    assert_eq!(live["subprotocol"], "foxglove.sdk.v1", "{live}");
    let channels = &live["channels"];
    assert_eq!(channels[&wanted[0]], "trackdrop::UavState");
    assert_eq!(channels[&wanted[2]], "foxglove.LocationFix");
    assert_eq!(channels[&wanted[4]], "foxglove.FrameTransforms");
    assert_eq!(channels[&wanted[5]], "foxglove.SceneUpdate");
    assert_eq!(channels[&wanted[6]], "foxglove.CompressedImage");
    let decoded = &live["decoded"];
    let height = decoded[&wanted[0]]["height_above_ground_m"]
        .as_f64()
        .unwrap();
    assert!((10.0..40.0).contains(&height), "{live}");
    // The target on the map near the UAV (the SIL flies within 100 m of it).
    let (uav, target) = (&decoded[&wanted[2]], &decoded[&wanted[3]]);
    let apart_deg = (uav["latitude"].as_f64().unwrap() - target["latitude"].as_f64().unwrap())
        .hypot(uav["longitude"].as_f64().unwrap() - target["longitude"].as_f64().unwrap());
    assert!(apart_deg < 0.002, "{live}");
    assert_eq!(decoded[&wanted[6]]["format"], "jpeg", "{live}");
    assert_eq!(channels[&wanted[7]], "foxglove.Log");
    assert!(decoded[&wanted[7]]["name"].is_string(), "{live}");
    // The detector's boxes on the thumbnails, in their pixels (320 wide).
    assert_eq!(channels[&wanted[8]], "foxglove.ImageAnnotations");
    let corner = &decoded[&wanted[8]]["points"][0]["points"][2];
    assert!(
        (0.0..=320.0).contains(&corner["x"].as_f64().unwrap()),
        "{live}"
    );

    // The click, through the station and the gateway, on the vehicle's bus: signed, fresh, and
    // accepted by the planner's own check.
    let command = wait_for(GIVE_UP, || commands.try_recv().unwrap())
        .expect("the authorization on the vehicle's bus");
    assert_eq!(command.action, OperatorAction::Authorize);
    let mut authorizer = Authorizer::new(
        &vehicle,
        &[OperatorKey {
            key_id: 1,
            public_key_hex: DEMO_PUBLIC_KEY.into(),
        }],
    )
    .unwrap();
    let unix_ms = trackdrop_runtime::unix_ms();
    authorizer
        .apply(&command, unix_ms)
        .expect("a valid authorization");
    let authorized_track = command.target_track_id;
    assert!(authorizer.check(authorized_track, unix_ms).is_ok());

    // The command line beside the page: `tail` prints what the vehicle routes, `abort` wins.
    let zenoh_endpoint = format!("tcp/127.0.0.1:{zenoh}");
    let tail = Command::new(bin("trackdrop"))
        .args([
            "tail",
            "fusion/tracks",
            "--count",
            "3",
            "--vehicle",
            &vehicle,
        ])
        .args(["--connect", &zenoh_endpoint])
        .output()
        .unwrap();
    assert!(tail.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&tail.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert!(lines
        .iter()
        .all(|t| t["tracks"].is_array() && t["header"]["source"] == "fusion"));
    let abort = Command::new(bin("trackdrop"))
        .args(["abort", "--vehicle", &vehicle, "--connect", &zenoh_endpoint])
        .arg("--key")
        .arg(demo_operator_key())
        .status()
        .unwrap();
    assert!(abort.success());
    let command = wait_for(GIVE_UP, || {
        std::iter::from_fn(|| commands.try_recv().unwrap())
            .find(|c| c.action == OperatorAction::Abort)
    })
    .expect("the abort on the vehicle's bus");
    authorizer.apply(&command, unix_ms).expect("a valid abort");
    assert!(
        authorizer.check(authorized_track, unix_ms).is_err(),
        "nothing is authorized after an abort"
    );
}
