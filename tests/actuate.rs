//! `trackdrop actuate` against the real simulator, bridge, gimbal service and planner on the
//! iceoryx2 bus: it turns the simulator's gimbal (the gimbal service yields meanwhile), flies a
//! velocity setpoint, and fires the gripper only on the ground, disarmed, with a valid key.

use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, PayloadPhase, ServiceState, SimTruth, VehicleStatus};

fn actuate(vehicle: &str, args: &[&str]) -> Output {
    Command::new(bin("trackdrop"))
        .args(["actuate", "--vehicle", vehicle])
        .args(args)
        .output()
        .unwrap()
}

fn text(output: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// The number after `label` in `text` ("yaw +0.300 rad/s" -> 0.3).
fn number_after(text: &str, label: &str) -> f64 {
    let at = text
        .find(label)
        .unwrap_or_else(|| panic!("no `{label}` in {text}"));
    text[at + label.len()..]
        .trim_start()
        .split(|c: char| !(c.is_ascii_digit() || "+-.".contains(c)))
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number after `{label}` in {text}"))
}

fn vehicle_status(
    statuses: &mut <IpcBus as Transport>::Subscriber<VehicleStatus>,
    accept: impl Fn(&VehicleStatus) -> bool,
) -> Option<VehicleStatus> {
    wait_for(GIVE_UP, || {
        let mut last = None;
        while let Some(v) = statuses.try_recv().unwrap() {
            last = Some(v);
        }
        last.filter(|v| accept(v))
    })
}

fn sim(vehicle: &str, config: &Path) -> Running {
    service("trackdrop-sim", vehicle, Some(config))
}

#[test]
fn actuate_turns_the_gimbal_flies_a_setpoint_and_releases_only_on_the_ground_with_a_key() {
    let _serial = serial();
    let vehicle = unique_vehicle("actuate");
    let dir = tempfile::tempdir().unwrap();
    let (airborne, bridge_config) = sim_and_bridge(dir.path(), "");
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut statuses = bus.subscriber(topics::VEHICLE_STATUS).unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let planner_config = Path::new(REPO_ROOT).join("deploy/sil/planner.toml");
    let mut flying = sim(&vehicle, &airborne);
    let _bridge = service("trackdrop-autopilot", &vehicle, Some(&bridge_config));
    let _gimbal = service("trackdrop-gimbal", &vehicle, None);
    let _planner = service("trackdrop-planner", &vehicle, Some(&planner_config));
    vehicle_status(&mut statuses, |v| v.armed).expect("the flying vehicle's status");

    // The gimbal at 0.3 rad/s of yaw for 2 s: measured by the bridge from the simulator, and
    // the gimbal service steps aside meanwhile.
    let mut child = Command::new(bin("trackdrop"))
        .args(["actuate", "--vehicle", &vehicle])
        .args(["gimbal", "--yaw-rate", "0.3", "--for", "2s"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut yielded = false;
    while child.try_wait().unwrap().is_none() {
        while let Some(h) = heartbeats.try_recv().unwrap() {
            yielded |= h.header.source.as_str() == "gimbal"
                && h.state == ServiceState::Degraded
                && h.reason.as_str() == "yielding the gimbal to trackdrop actuate";
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(yielded, "the gimbal service never said it yielded");
    let turned = child.wait_with_output().unwrap();
    let out = text(&turned);
    assert!(turned.status.success(), "{out}");
    let yaw = number_after(&out, "gimbal: yaw");
    assert!((yaw - 0.3).abs() < 0.05, "{out}");
    assert!(number_after(&out, "tilt").abs() < 0.05, "{out}");
    assert!(out.contains("take the gimbal -> Accepted"), "{out}");

    // 3 m/s east for 3 s: the bridge asks for GUIDED, the simulated vehicle turns east.
    let flown = actuate(
        &vehicle,
        &["guidance", "--velocity", "0,3,0", "--for", "3s"],
    );
    let out = text(&flown);
    assert!(flown.status.success(), "{out}");
    assert!(out.contains("set GUIDED -> Accepted"), "{out}");
    let reached: Vec<f64> = out
        .split("velocity at the end (")
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .unwrap()
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    assert!(
        (reached[1] - 3.0).abs() < 1.0 && reached[0].abs() < 1.5,
        "{out}"
    );

    // Armed in the air: no bench release, whatever the key.
    let key = demo_operator_key();
    let key = key.to_str().unwrap();
    let armed = actuate(&vehicle, &["release", "--key", key]);
    assert!(!armed.status.success());
    assert!(
        text(&armed).contains("refused: the vehicle is armed"),
        "{}",
        text(&armed)
    );

    // The same vehicle on the ground, disarmed (the simulator restarted there, its camera on
    // legs 0.3 m up).
    flying.signal(libc::SIGTERM);
    flying.wait_exit(Duration::from_secs(5));
    let ground = dir.path().join("on-the-ground.toml");
    let scenario =
        std::fs::read_to_string(Path::new(REPO_ROOT).join("deploy/scenarios/drop-20m.toml"))
            .unwrap()
            .replace(
                "start_ned_m = [-40.0, 0.0, -20.0]",
                "start_ned_m = [-40.0, 0.0, -0.3]",
            );
    std::fs::write(&ground, scenario).unwrap();
    let sim_config = std::fs::read_to_string(&airborne).unwrap();
    let scenario_line = sim_config.lines().next().unwrap();
    let on_ground = dir.path().join("sim-ground.toml");
    std::fs::write(
        &on_ground,
        sim_config.replace(
            scenario_line,
            &format!("scenario = \"{}\"", ground.display()),
        ),
    )
    .unwrap();
    let _landed = sim(&vehicle, &on_ground);
    vehicle_status(&mut statuses, |v| !v.armed).expect("the vehicle on the ground, disarmed");

    // A key the planner does not know signs nothing it accepts.
    let wrong = dir.path().join("wrong.key");
    assert!(trackdrop(&["keygen", "--out", wrong.to_str().unwrap()])
        .status
        .success());
    let refused = actuate(&vehicle, &["release", "--key", wrong.to_str().unwrap()]);
    assert!(!refused.status.success());
    assert!(
        text(&refused).contains("refused by the planner: bench release refused: bad signature"),
        "{}",
        text(&refused)
    );
    let carried = wait_for(GIVE_UP, || truth.try_recv().unwrap()).expect("the simulator's truth");
    assert_eq!(
        carried.payload,
        PayloadPhase::Carried,
        "nothing was released"
    );

    // The operator's key: the autopilot accepts, and says the load is off.
    // A loaded machine may take longer than the default 5 s to see the gripper open.
    let released = actuate(&vehicle, &["release", "--key", key, "--timeout", "20s"]);
    let out = text(&released);
    assert!(released.status.success(), "{out}");
    assert!(out.contains("release -> Accepted"), "{out}");
    assert!(out.contains("payload: released (StatusText)"), "{out}");
    let off = wait_for(GIVE_UP, || {
        let mut last: Option<SimTruth> = None;
        while let Some(t) = truth.try_recv().unwrap() {
            last = Some(t);
        }
        last.filter(|t| t.payload != PayloadPhase::Carried)
    });
    assert!(off.is_some(), "the simulator's payload never left the hook");
}
