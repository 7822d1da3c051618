//! One ground station, several vehicles, mutual TLS: two vehicles under their own supervisors
//! whose routers listen with TLS only to certificates of the fleet's CA (made with `trackdrop
//! certs`), a third that is off, and `trackdrop ground --config` following all three. Each
//! vehicle's health reaches its own page, a command reaches only the vehicle it was signed
//! for, Abort-all reaches every connected vehicle and says which one it could not reach, and
//! the command-line tools need the station's certificate to get in.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::common::*;
use trackdrop_authorization::{Authorizer, OperatorKey};
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{topics, OperatorAction, OperatorCommand};

const DEMO_PUBLIC_KEY: &str = "66ce1f8b190d91f6eb0425e5c797f48241cd7f9c2d012635ceb3148158171c6b";

struct Vehicle {
    name: String,
    tls_port: u16,
    _supervisor: Running,
}

/// A vehicle: the supervisor's router (loopback TCP for its gateway, mutual TLS for the
/// ground) and the gateway, which carries operator commands onto the vehicle's bus.
fn vehicle(dir: &Path, tls: &Path, label: &str) -> Vehicle {
    let name = unique_vehicle(label);
    let dir = dir.join(label);
    std::fs::create_dir_all(&dir).unwrap();
    let (tcp_port, tls_port) = (free_port(), free_port());
    std::fs::write(
        dir.join("gateway.toml"),
        format!(
            "[zenoh]\nmode = \"client\"\nlisten = []\nconnect = [\"tcp/127.0.0.1:{tcp_port}\"]\n\
             [[routes]]\ntopic = \"ground/operator_command\"\ndirection = \"from_ground\"\n"
        ),
    )
    .unwrap();
    let tls = tls.display();
    let supervisor = format!(
        "health_period_ms = 100\n[supervisor.zenoh]\nmode = \"router\"\n\
         listen = [\"tcp/127.0.0.1:{tcp_port}\", \"tls/localhost:{tls_port}\"]\n\
         [supervisor.zenoh.tls]\nroot_ca_certificate = \"{tls}/ca.pem\"\n\
         certificate = \"{tls}/router.pem\"\nprivate_key = \"{tls}/router.key\"\n"
    );
    let services = "[[service]]\nname = \"gateway\"\nbinary = \"trackdrop-gateway\"\nconfig = \"gateway.toml\"\n";
    let deploy = deploy_file(&dir, &name, &supervisor, services);
    let supervisor = Running::spawn(Command::new(bin("trackdrop")).arg("run").arg(&deploy));
    Vehicle {
        name,
        tls_port,
        _supervisor: supervisor,
    }
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn next_command<S: Subscriber<OperatorCommand>>(commands: &mut S) -> Option<OperatorCommand> {
    wait_for(GIVE_UP, || commands.try_recv().unwrap())
}

#[test]
fn one_station_follows_and_commands_several_vehicles_over_mutual_tls() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let tls = dir.path().join("tls");
    make_certs(
        &tls,
        &[
            ("router", "router", &["localhost"]),
            ("ground", "station", &[]),
        ],
    );
    let (a, b) = (
        vehicle(dir.path(), &tls, "fleet-a"),
        vehicle(dir.path(), &tls, "fleet-b"),
    );
    let off = unique_vehicle("fleet-off");
    let http_address = format!("127.0.0.1:{}", free_port());
    let key = demo_operator_key();
    let entry = |name: &str, port: u16| {
        format!(
            "[[vehicle]]\nname = \"{name}\"\nconnect = [\"tls/localhost:{port}\"]\nkey = \"{}\"\n\
             tls = {{ root_ca_certificate = \"tls/ca.pem\", certificate = \"tls/ground.pem\", private_key = \"tls/ground.key\" }}\n",
            key.display()
        )
    };
    let station = dir.path().join("station.toml");
    std::fs::write(
        &station,
        format!(
            "listen = \"{http_address}\"\n{}{}{}",
            entry(&a.name, a.tls_port),
            entry(&b.name, b.tls_port),
            entry(&off, free_port())
        ),
    )
    .unwrap();
    let bus_a = IpcBus::open(&a.name, "test").unwrap();
    let bus_b = IpcBus::open(&b.name, "test").unwrap();
    let mut commands_a = bus_a.subscriber(topics::OPERATOR_COMMAND).unwrap();
    let mut commands_b = bus_b.subscriber(topics::OPERATOR_COMMAND).unwrap();
    let _ground = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["ground", "--config"])
            .arg(&station),
    );

    // Both vehicles connected and their health on their own pages; the one that is off is
    // shown as unreachable, and holds nobody up.
    let fleet = wait_for(Duration::from_secs(30), || {
        let (status, body) = std::net::TcpStream::connect(&http_address)
            .ok()
            .map(|_| http("GET", &http_address, "/api/vehicles", None))?;
        let fleet = json(&body);
        let connected = fleet
            .as_array()?
            .iter()
            .filter(|v| v["link"]["state"] == "connected");
        (status == 200 && connected.count() == 2).then_some(fleet)
    })
    .expect("both vehicles connected");
    let fleet = fleet.as_array().unwrap();
    assert_eq!(fleet.len(), 3);
    assert_eq!(fleet[2]["name"], off.as_str());
    assert_eq!(fleet[2]["link"]["state"], "unreachable", "{fleet:?}");
    for v in [&a, &b] {
        let path = format!("/api/snapshot?vehicle={}", v.name);
        let services = wait_for(GIVE_UP, || {
            let snapshot = json(&http("GET", &http_address, &path, None).1);
            let services = snapshot["services"].as_array()?.clone();
            let running = services.iter().any(|s| s["reported"] == "Running");
            (snapshot["vehicle"] == v.name.as_str() && running).then_some(services)
        })
        .expect("the vehicle's health table on its page, its gateway running");
        assert_eq!(services[0]["name"], "gateway");
    }
    let (status, body) = http("GET", &http_address, "/api/snapshot?vehicle=nobody", None);
    assert_eq!(status, 404, "{body}");

    // The page, in a real browser: every vehicle listed, the chosen one live, the off one shown
    // as unreachable (with none of the other vehicle's services left on screen).
    let page = Command::new(python())
        .arg(peer_script("fleet_page_check.py"))
        .arg(format!("http://{http_address}/"))
        .args([&b.name, &off])
        .stderr(std::process::Stdio::inherit())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&page.stdout);
    assert!(page.status.success(), "the page check failed: {out}");
    let summary = json(out.lines().last().expect("a summary"));
    assert_eq!(
        summary["listed"],
        serde_json::json!([a.name, b.name, off]),
        "{summary}"
    );
    assert_eq!(summary["off_link"], "unreachable", "{summary}");
    assert_eq!(summary["off_services"], 0, "{summary}");
    assert_eq!(summary["abort_all_shown"], true, "{summary}");

    // A command is signed for one vehicle and reaches only that one.
    let request = format!("{{\"vehicle\": \"{}\", \"track_id\": 7}}", b.name);
    let (status, body) = http("POST", &http_address, "/api/authorize", Some(&request));
    assert_eq!(status, 200, "{body}");
    let command = next_command(&mut commands_b).expect("the authorization on b's bus");
    let keys = [OperatorKey {
        key_id: 1,
        public_key_hex: DEMO_PUBLIC_KEY.into(),
    }];
    let now = trackdrop_runtime::unix_ms();
    let mut authorizer_b = Authorizer::new(&b.name, &keys).unwrap();
    authorizer_b.apply(&command, now).expect("valid on b");
    assert_eq!(command.target_track_id, 7);
    let mut authorizer_a = Authorizer::new(&a.name, &keys).unwrap();
    assert!(
        authorizer_a.apply(&command, now).is_err(),
        "b's command is worthless on a"
    );
    assert!(
        commands_a.try_recv().unwrap().is_none(),
        "nothing reached a"
    );

    // Abort all: both connected vehicles get it; the station says which one it could not reach.
    let (status, body) = http("POST", &http_address, "/api/abort", Some("{\"all\": true}"));
    assert_eq!(status, 502, "{body}");
    assert!(body.contains(&format!("{off}: NOT sent")), "{body}");
    for commands in [&mut commands_a, &mut commands_b] {
        let command = next_command(commands).expect("the abort on each vehicle's bus");
        assert_eq!(command.action, OperatorAction::Abort);
    }

    // The command line needs the station's certificate too.
    let ca = tls.join("ca.pem");
    let endpoint = format!("tls/localhost:{}", a.tls_port);
    let status = |extra: &[&str]| {
        let mut args = vec!["status", "--connect", &endpoint, "--vehicle", &a.name];
        args.extend(["--tls-ca", ca.to_str().unwrap(), "--timeout-s", "5"]);
        args.extend(extra);
        trackdrop(&args)
    };
    let cert = tls.join("ground.pem");
    let key = tls.join("ground.key");
    let with_cert = status(&[
        "--tls-cert",
        cert.to_str().unwrap(),
        "--tls-key",
        key.to_str().unwrap(),
    ]);
    assert!(with_cert.status.success(), "{with_cert:?}");
    assert!(String::from_utf8_lossy(&with_cert.stdout).contains("gateway"));
    let without = status(&[]);
    assert!(!without.status.success());
    assert!(
        String::from_utf8_lossy(&without.stderr).contains("cannot reach vehicle"),
        "{without:?}"
    );
}
