//! The supervisor as a user runs it: `trackdrop run DEPLOY`, real service processes, signals.

use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{recv_timeout, Subscriber, Transport};
use trackdrop_messages::{
    topics, EventKind, Health, Heartbeat, LogLevel, LogLine, ServiceEvent, SupervisedState,
};

const SERVICES: &str = r#"
[[service]]
name = "echo"
binary = "trackdrop-echo"

[[service]]
name = "ticker"
binary = "trackdrop-ticker"
after = ["echo"]
"#;

struct Vehicle {
    _dir: tempfile::TempDir,
    deploy: std::path::PathBuf,
    bus: IpcBus,
    health: <IpcBus as Transport>::Subscriber<Health>,
}

impl Vehicle {
    fn new(test: &str, supervisor: &str) -> Self {
        let vehicle = unique_vehicle(test);
        let dir = tempfile::tempdir().unwrap();
        let deploy = deploy_file(dir.path(), &vehicle, supervisor, SERVICES);
        let bus = IpcBus::open(&vehicle, "test").unwrap();
        let health = bus.subscriber(topics::HEALTH).unwrap();
        Self {
            _dir: dir,
            deploy,
            bus,
            health,
        }
    }

    fn start(&self) -> Running {
        Running::spawn(Command::new(bin("trackdrop")).arg("run").arg(&self.deploy))
    }

    /// The next health table in which `accept` holds.
    fn health_where(
        &mut self,
        timeout: Duration,
        accept: impl Fn(&Health) -> bool,
    ) -> Option<Health> {
        let (bus, health) = (&self.bus, &mut self.health);
        wait_for(timeout, || {
            recv_timeout(bus, health, Duration::from_millis(50))
                .unwrap()
                .filter(|h| accept(h))
        })
    }

    fn all_running(&mut self, timeout: Duration) -> Option<Health> {
        self.health_where(timeout, |h| {
            h.services.len() == 2
                && h.services
                    .iter()
                    .all(|s| s.state == SupervisedState::Running && s.heartbeat_age_ns != u64::MAX)
        })
    }
}

fn pid_of(health: &Health, name: &str) -> u32 {
    health
        .services
        .iter()
        .find(|s| s.name.as_str() == name)
        .unwrap()
        .pid
}

const FAST: &str = "health_period_ms = 50\nheartbeat_timeout_ms = 600\nstop_grace_ms = 2000";

#[test]
fn a_sigkilled_service_is_back_and_beating() {
    let _serial = serial();
    let mut vehicle = Vehicle::new("sigkill", FAST);
    let mut events = vehicle.bus.subscriber(topics::SERVICE_EVENT).unwrap();
    let mut beats = vehicle.bus.subscriber(topics::HEARTBEAT).unwrap();
    let mut log = vehicle.bus.subscriber(topics::LOG).unwrap();
    let _supervisor = vehicle.start();
    let health = vehicle
        .all_running(GIVE_UP)
        .expect("the services never all ran");
    let old = pid_of(&health, "echo");
    while events.try_recv().unwrap().is_some() {}

    let killed = Instant::now();
    kill(old, libc::SIGKILL);
    let beat = wait_for(GIVE_UP, || {
        let beat: Heartbeat =
            recv_timeout(&vehicle.bus, &mut beats, Duration::from_millis(20)).unwrap()?;
        (beat.header.source.as_str() == "echo" && beat.pid != old).then_some(beat)
    })
    .expect("no heartbeat from a new echo");
    let back_after = killed.elapsed();
    eprintln!(
        "echo back and beating {} ms after SIGKILL",
        back_after.as_millis()
    );

    let mut kinds = Vec::new();
    while let Some(event) = events.try_recv().unwrap() {
        let event: ServiceEvent = event;
        if event.service.as_str() == "echo" {
            kinds.push((event.kind, event.exit_code));
        }
    }
    assert!(
        kinds.contains(&(EventKind::Exited, -libc::SIGKILL)),
        "{kinds:?}"
    );
    assert!(
        kinds.iter().any(|(k, _)| *k == EventKind::Restarted),
        "{kinds:?}"
    );
    let health = vehicle
        .health_where(GIVE_UP, |h| {
            h.services
                .iter()
                .any(|s| s.name.as_str() == "echo" && s.pid == beat.pid && s.restarts == 1)
        })
        .expect("the health table does not show the restart");
    assert_eq!(
        pid_of(&health, "ticker"),
        pid_of(&vehicle.all_running(GIVE_UP).unwrap(), "ticker")
    );
    // The supervisor's own account of it, on the bus with the services' lines (the flight log
    // and the ground show them): the exit it saw, at warning level.
    let said = wait_for(GIVE_UP, || {
        let line: LogLine =
            recv_timeout(&vehicle.bus, &mut log, Duration::from_millis(20)).unwrap()?;
        let message = line.message.as_str().to_owned();
        (line.header.source.as_str() == "supervisor" && message.contains("service exited"))
            .then_some((line.level, message))
    })
    .expect("no line from the supervisor on the bus");
    assert_eq!(said.0, LogLevel::Warn, "{said:?}");
    assert!(said.1.contains("service=echo"), "{said:?}");
}

#[test]
fn a_hung_service_is_killed_for_its_missing_heartbeats_and_restarted() {
    let _serial = serial();
    let mut vehicle = Vehicle::new("hung", FAST);
    let mut events = vehicle.bus.subscriber(topics::SERVICE_EVENT).unwrap();
    let _supervisor = vehicle.start();
    let health = vehicle
        .all_running(GIVE_UP)
        .expect("the services never all ran");
    let old = pid_of(&health, "ticker");
    kill(old, libc::SIGSTOP);
    let missed = wait_for(GIVE_UP, || {
        let event: ServiceEvent =
            recv_timeout(&vehicle.bus, &mut events, Duration::from_millis(20)).unwrap()?;
        (event.kind == EventKind::HeartbeatMissed && event.pid == old).then_some(event)
    })
    .expect("the supervisor did not notice the silent ticker");
    assert!(
        missed.detail.as_str().contains("no heartbeat"),
        "{}",
        missed.detail
    );
    let killed = wait_for(GIVE_UP, || (!alive(old)).then_some(()));
    assert!(killed.is_some(), "the hung process was left running");
    vehicle
        .health_where(GIVE_UP, |h| {
            h.services.iter().any(|s| {
                s.name.as_str() == "ticker"
                    && s.pid != old
                    && s.state == SupervisedState::Running
                    && s.heartbeat_age_ns != u64::MAX
            })
        })
        .expect("the ticker was not restarted");
}

#[test]
fn a_sigkilled_supervisor_leaves_no_orphans_and_a_new_one_starts_cleanly() {
    let _serial = serial();
    let mut vehicle = Vehicle::new("orphans", FAST);
    let first = vehicle.start();
    let health = vehicle
        .all_running(GIVE_UP)
        .expect("the services never all ran");
    let children = [pid_of(&health, "echo"), pid_of(&health, "ticker")];
    first.signal(libc::SIGKILL);
    let gone = wait_for(GIVE_UP, || {
        children.iter().all(|&pid| !alive(pid)).then_some(())
    });
    assert!(
        gone.is_some(),
        "children outlived their supervisor: {children:?}"
    );
    drop(first);

    let _second = vehicle.start();
    let health = vehicle
        .health_where(GIVE_UP, |h| {
            h.services.iter().all(|s| {
                s.state == SupervisedState::Running
                    && s.heartbeat_age_ns != u64::MAX
                    && !children.contains(&s.pid)
            })
        })
        .expect("a new supervisor did not bring the services up over the stale resources");
    assert_eq!(health.services.len(), 2);
}

#[test]
fn sigterm_stops_every_service_and_the_supervisor_exits_cleanly() {
    let _serial = serial();
    let mut vehicle = Vehicle::new("sigterm", FAST);
    let mut supervisor = vehicle.start();
    let health = vehicle
        .all_running(GIVE_UP)
        .expect("the services never all ran");
    let children = [pid_of(&health, "echo"), pid_of(&health, "ticker")];
    supervisor.signal(libc::SIGTERM);
    let status = supervisor
        .wait_exit(Duration::from_secs(5))
        .expect("the supervisor did not stop");
    assert!(status.success(), "{status}");
    assert!(
        children.iter().all(|&pid| !alive(pid)),
        "services outlived a clean stop"
    );
}

#[test]
fn trackdrop_status_prints_the_health_table_over_zenoh() {
    let _serial = serial();
    let port = free_port();
    let supervisor_settings = format!(
        "{FAST}\n[supervisor.zenoh]\nmode = \"router\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\nmulticast_scouting = false"
    );
    let mut vehicle = Vehicle::new("status", &supervisor_settings);
    let _supervisor = vehicle.start();
    vehicle
        .all_running(GIVE_UP)
        .expect("the services never all ran");
    let name = vehicle_name(&vehicle);
    let output = Command::new(bin("trackdrop"))
        .args([
            "status",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--vehicle",
            &name,
            "--timeout-s",
            "10",
        ])
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let lines: Vec<&str> = table.lines().collect();
    assert!(lines[0].starts_with("SERVICE"), "{table}");
    for service in ["echo", "ticker"] {
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with(service) && l.contains("running")),
            "no running {service} in:\n{table}"
        );
    }
}

fn vehicle_name(vehicle: &Vehicle) -> String {
    let text = std::fs::read_to_string(&vehicle.deploy).unwrap();
    text.lines()
        .next()
        .unwrap()
        .split('"')
        .nth(1)
        .unwrap()
        .to_owned()
}

#[test]
fn status_without_a_vehicle_says_so_instead_of_hanging_or_panicking() {
    let port = free_port();
    let output = Command::new(bin("trackdrop"))
        .args([
            "status",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--timeout-s",
            "1",
        ])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("is `trackdrop run` up"), "{stderr}");
}

/// `trackdrop run --check DEPLOY`, run in the repository.
fn check_deploy(deploy: &std::path::Path) -> std::process::Output {
    Command::new(bin("trackdrop"))
        .args(["run", "--check"])
        .arg(deploy)
        .current_dir(REPO_ROOT)
        .output()
        .unwrap()
}

#[test]
fn an_invalid_deploy_file_is_refused_with_the_config_exit_code_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let deploy = deploy_file(
        dir.path(),
        "v",
        "",
        &SERVICES.replace("after = [\"echo\"]", "after = [\"camera\"]"),
    );
    let output = check_deploy(&deploy);
    assert_eq!(output.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&output.stderr).contains("camera"));
}

fn check_ticker_config(text: &str) -> std::process::Output {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("ticker.toml");
    std::fs::write(&config, text).unwrap();
    Command::new(bin("trackdrop-ticker"))
        .arg("--check")
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap()
}

#[test]
fn a_service_with_a_misspelt_config_key_exits_with_the_config_code_and_names_the_key() {
    let output = check_ticker_config("rate_hzz = 5.0\n");
    assert_eq!(output.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&output.stderr).contains("rate_hzz"));
}

#[test]
fn a_valid_service_config_is_printed_with_its_defaults_filled_in() {
    let output = check_ticker_config("rate_hz = 5.0\n");
    assert!(output.status.success());
    let printed = String::from_utf8_lossy(&output.stdout);
    assert!(
        printed.contains("rate_hz = 5.0") && printed.contains("answer_timeout_s = 1.0"),
        "{printed}"
    );
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn the_shipped_deploy_files_and_every_service_config_they_name_pass_the_check() {
    let sil = check_deploy(std::path::Path::new("deploy/sil.toml"));
    assert!(
        sil.status.success(),
        "{}",
        String::from_utf8_lossy(&sil.stderr)
    );
    // The flight deploy, as a user provisions it: refused until its router's TLS certificates
    // exist (named in the refusal), then valid once `trackdrop certs` has made them.
    let dir = tempfile::tempdir().unwrap();
    let deploy = dir.path().join("deploy");
    copy_dir(&std::path::Path::new(REPO_ROOT).join("deploy"), &deploy);
    let _ = std::fs::remove_dir_all(deploy.join("flight/tls"));
    let flight = deploy.join("flight.toml");
    let unprovisioned = check_deploy(&flight);
    assert_eq!(unprovisioned.status.code(), Some(78));
    let stderr = String::from_utf8_lossy(&unprovisioned.stderr);
    assert!(stderr.contains("flight/tls/ca.pem"), "{stderr}");
    make_certs(
        &deploy.join("flight/tls"),
        &[("uav1", "router", &["192.168.144.10"])],
    );
    let provisioned = check_deploy(&flight);
    assert!(
        provisioned.status.success(),
        "{}",
        String::from_utf8_lossy(&provisioned.stderr)
    );

    // The same deploy on a 57600-baud telemetry radio: its four 50 Hz streams alone need about
    // 90 kbit/s, so the check refuses it, naming the load and the largest streams.
    let autopilot = deploy.join("flight/autopilot.toml");
    let shipped = std::fs::read_to_string(&autopilot).unwrap();
    assert!(shipped.contains(":921600\""), "{shipped}");
    std::fs::write(&autopilot, shipped.replace(":921600\"", ":57600\"")).unwrap();
    let radio = check_deploy(&flight);
    assert_eq!(radio.status.code(), Some(78));
    let stderr = String::from_utf8_lossy(&radio.stderr);
    assert!(
        stderr.contains("autopilot:") && stderr.contains("of 57600 baud"),
        "{stderr}"
    );
    assert!(
        stderr.contains("GIMBAL_DEVICE_ATTITUDE_STATUS at 50 Hz"),
        "{stderr}"
    );
}

#[test]
fn a_deploy_whose_service_config_is_invalid_is_refused_naming_the_service_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("ticker.toml"), "rate_hzz = 5.0\n").unwrap();
    let deploy = deploy_file(
        dir.path(),
        "v",
        "",
        "[[service]]\nname = \"tick\"\nbinary = \"trackdrop-ticker\"\nconfig = \"ticker.toml\"\n",
    );
    let output = check_deploy(&deploy);
    assert_eq!(output.status.code(), Some(78));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("tick:") && stderr.contains("rate_hzz"),
        "{stderr}"
    );
}

/// `trackdrop run` checks every service's config as `--check` does before it starts any: the
/// two agree, and a broken config stops the run at once.
#[test]
fn a_run_with_an_invalid_service_config_starts_nothing_and_exits_with_the_config_code() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("ticker.toml"), "rate_hz = -1.0\n").unwrap();
    let vehicle = unique_vehicle("run-invalid");
    let deploy = deploy_file(
        dir.path(),
        &vehicle,
        "",
        &SERVICES.replace(
            "binary = \"trackdrop-ticker\"\n",
            "binary = \"trackdrop-ticker\"\nconfig = \"ticker.toml\"\n",
        ),
    );
    let output = Command::new(bin("trackdrop"))
        .arg("run")
        .arg(&deploy)
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(78), "{output:?}");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("ticker") && stderr.contains("rate_hz"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("supervising"),
        "something started: {stderr}"
    );
}

/// A service the supervisor gives up on (here: killed past its `max_restarts`) leaves the
/// others running, and the run, once stopped, ends in failure naming it.
#[test]
fn a_run_that_gave_a_service_up_ends_in_failure_and_says_which() {
    let _serial = serial();
    let vehicle_id = unique_vehicle("gave-up");
    let dir = tempfile::tempdir().unwrap();
    let services = SERVICES.replace(
        "binary = \"trackdrop-echo\"\n",
        "binary = \"trackdrop-echo\"\nmax_restarts = 1\n",
    );
    let bus = IpcBus::open(&vehicle_id, "test").unwrap();
    let mut vehicle = Vehicle {
        deploy: deploy_file(dir.path(), &vehicle_id, FAST, &services),
        health: bus.subscriber(topics::HEALTH).unwrap(),
        bus,
        _dir: dir,
    };
    let log = vehicle._dir.path().join("supervisor.log");
    let mut supervisor = Running::spawn(
        Command::new(bin("trackdrop"))
            .arg("run")
            .arg(&vehicle.deploy)
            .stderr(std::fs::File::create(&log).unwrap()),
    );
    let first = vehicle
        .all_running(GIVE_UP)
        .expect("the services never all ran");
    let old = pid_of(&first, "echo");
    kill(old, libc::SIGKILL);
    let again = vehicle
        .health_where(GIVE_UP, |h| {
            let echo = h.services.iter().find(|s| s.name.as_str() == "echo");
            echo.is_some_and(|s| s.pid != old && s.pid != 0 && s.state == SupervisedState::Running)
        })
        .expect("echo restarted once");
    kill(pid_of(&again, "echo"), libc::SIGKILL);
    let gave_up = vehicle.health_where(GIVE_UP, |h| {
        h.services
            .iter()
            .any(|s| s.name.as_str() == "echo" && s.state == SupervisedState::GaveUp)
    });
    assert!(gave_up.is_some(), "the supervisor did not give echo up");
    supervisor.signal(libc::SIGTERM);
    let status = supervisor
        .wait_exit(Duration::from_secs(10))
        .expect("the supervisor stopped");
    assert_eq!(status.code(), Some(1), "{status:?}");
    let stderr = std::fs::read_to_string(&log).unwrap();
    assert!(stderr.contains("gave up on echo"), "{stderr}");
}
