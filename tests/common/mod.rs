//! Helpers for the multi-process tests: the workspace's binaries, unique names, child processes
//! that never outlive a test, and waiting with a deadline instead of sleeping.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The repository's root: deploy files, fixtures, peers and the test virtual environment.
pub const REPO_ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// The folder cargo builds every workspace binary into (`cargo build --workspace` first): this
/// test binary lives in its `deps/`.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    exe.parent()
        .and_then(Path::parent)
        .expect("the binary folder above deps/")
        .to_owned()
}

pub fn bin(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.is_file(),
        "{} is missing: run `cargo build --workspace` before the tests",
        path.display()
    );
    path
}

/// A vehicle id of its own, so that iceoryx2 services and Zenoh keys of parallel tests and
/// earlier runs never meet.
pub fn unique_vehicle(test: &str) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed),
        test
    )
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Tests that start services take this, one at a time: they share two cores, and iceoryx2's
/// shared state (a dead node's cleanup by whichever node opens next) is the whole machine's, so
/// one test's restarts must not meet another's services.
pub fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A child process that is SIGKILLed and reaped when the guard drops, even if the test fails.
pub struct Running {
    pub child: Child,
}

impl Running {
    pub fn spawn(command: &mut Command) -> Self {
        let child = command
            .stdin(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {command:?}: {e}"));
        Self { child }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn signal(&self, signal: i32) {
        kill(self.pid(), signal);
    }

    /// Waits for the process to exit by itself.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub fn kill(pid: u32, signal: i32) {
    // SAFETY: a plain syscall on a pid this test started.
    unsafe {
        libc::kill(pid as libc::pid_t, signal);
    }
}

/// Whether `pid` is a live process (a zombie waiting to be reaped counts as dead).
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => {
            let state = stat
                .rsplit(')')
                .next()
                .and_then(|rest| rest.split_whitespace().next());
            state != Some("Z") && state != Some("X")
        }
        Err(_) => false,
    }
}

/// Waits until each of `services` has sent a Running heartbeat on `beats`: a service says
/// Running only once it has subscribed to its inputs, so what is published after this reaches
/// it. False if one has not within `timeout`.
pub fn wait_running(
    beats: &mut impl trackdrop_bus::Subscriber<trackdrop_messages::Heartbeat>,
    services: &[&str],
    timeout: Duration,
) -> bool {
    let mut waiting: Vec<&str> = services.to_vec();
    wait_for(timeout, || {
        while let Ok(Some(beat)) = beats.try_recv() {
            if beat.state == trackdrop_messages::ServiceState::Running {
                waiting.retain(|s| *s != beat.header.source.as_str());
            }
        }
        waiting.is_empty().then_some(())
    })
    .is_some()
}

/// How long a test waits for something that must happen before it calls the test failed. Long,
/// because the test machine may be two loaded cores: a wait that succeeds ends as soon as the
/// thing happens, so only a failure pays for it. How fast things happen is measured in the
/// benchmarks and the chaos table, never asserted here.
pub const GIVE_UP: Duration = Duration::from_secs(30);

/// Polls `probe` until it yields a value or `timeout` passes.
pub fn wait_for<T>(timeout: Duration, mut probe: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(value) = probe() {
            return Some(value);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Runs `command` with `input` on its standard input and returns what it printed.
pub fn output_with_stdin(command: &mut Command, input: &[u8]) -> std::process::Output {
    use std::io::Write;
    let mut child = command
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {command:?}: {e}"));
    child.stdin.take().expect("piped").write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

/// The Python of the virtual environment that `scripts/setup.sh` makes, with the test peers
/// from PyPI (eclipse-zenoh, pymavlink, ...).
pub fn python() -> PathBuf {
    let path = Path::new(REPO_ROOT).join(".venv/bin/python");
    assert!(
        path.is_file(),
        "{} is missing: run scripts/setup.sh first (the README's test command does)",
        path.display()
    );
    path
}

pub fn peer_script(name: &str) -> PathBuf {
    Path::new(REPO_ROOT).join("tests/peers").join(name)
}

/// Runs a Python peer that ends by printing one JSON summary line; whether it succeeded, and
/// that summary (a peer that printed none fails the test here, with what it printed).
pub fn peer_summary<S: AsRef<std::ffi::OsStr>>(
    script: &str,
    args: impl IntoIterator<Item = S>,
) -> (bool, serde_json::Value) {
    let output = Command::new(python())
        .arg(peer_script(script))
        .args(args)
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&output.stdout);
    let last = out.lines().last().unwrap_or_default();
    let summary = serde_json::from_str(last)
        .unwrap_or_else(|e| panic!("{script} printed no summary ({e}): {out}"));
    (output.status.success(), summary)
}

/// A temporary deploy file; `services` is TOML for the `[[service]]` entries.
pub fn deploy_file(dir: &Path, vehicle: &str, supervisor: &str, services: &str) -> PathBuf {
    let path = dir.join("deploy.toml");
    std::fs::write(
        &path,
        format!("vehicle = \"{vehicle}\"\n[supervisor]\n{supervisor}\n{services}"),
    )
    .unwrap();
    path
}

/// A workspace service binary on `vehicle`'s bus, with an optional config file.
pub fn service(binary: &str, vehicle: &str, config: Option<&Path>) -> Running {
    named_service(binary, vehicle, None, config)
}

/// [`service`] under an instance name of its own (two of one kind on a bus).
pub fn named_service(
    binary: &str,
    vehicle: &str,
    name: Option<&str>,
    config: Option<&Path>,
) -> Running {
    let mut command = Command::new(bin(binary));
    command.args(["--vehicle", vehicle]);
    if let Some(name) = name {
        command.args(["--name", name]);
    }
    if let Some(config) = config {
        command.arg("--config").arg(config);
    }
    Running::spawn(&mut command)
}

/// Configs for the simulator (drop-20m, MAVLink on a free TCP port) and an autopilot bridge
/// that connects to it, written into `dir`; `bridge_extra` is appended to the bridge's TOML.
pub fn sim_and_bridge(dir: &Path, bridge_extra: &str) -> (PathBuf, PathBuf) {
    sim_and_bridge_with(dir, SimMount::RateServo, bridge_extra)
}

/// The simulator's gimbal mount, and what the bridge is told of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimMount {
    /// Its default: a rate servo that takes joint rates (the bridge needs
    /// `gimbal_pitch_rate = "joint"`, deploy/sil/autopilot.toml says why).
    RateServo,
    /// ArduPilot's servo mount (`MNT1_TYPE 1`): the bridge is told nothing, as with ArduPilot.
    ArdupilotServo,
}

/// [`sim_and_bridge`] with the simulator's gimbal behaving as `mount`.
pub fn sim_and_bridge_with(dir: &Path, mount: SimMount, bridge_extra: &str) -> (PathBuf, PathBuf) {
    let root = REPO_ROOT;
    let port = free_port();
    let mut scenario = PathBuf::from(format!("{root}/deploy/scenarios/drop-20m.toml"));
    let bridge_mount = match mount {
        SimMount::RateServo => "gimbal_pitch_rate = \"joint\"\n",
        SimMount::ArdupilotServo => {
            let text = std::fs::read_to_string(&scenario).unwrap();
            scenario = dir.join("drop-20m-ardupilot-mount.toml");
            std::fs::write(
                &scenario,
                format!("{text}\n[autopilot]\nmount = \"ardupilot_servo\"\n"),
            )
            .unwrap();
            ""
        }
    };
    let sim = dir.join("sim.toml");
    std::fs::write(
        &sim,
        format!(
            "scenario = \"{}\"\ntcp_listen = \"127.0.0.1:{port}\"\nudp_send = \"\"\n",
            scenario.display()
        ),
    )
    .unwrap();
    let bridge = dir.join("autopilot.toml");
    std::fs::write(
        &bridge,
        format!("connection = \"tcpout:127.0.0.1:{port}\"\nreconnect_s = 0.2\n{bridge_mount}{bridge_extra}"),
    )
    .unwrap();
    (sim, bridge)
}

/// The simulator in two processes, as beside ArduPilot SITL: the vehicle and its autopilot
/// (ArduPilot's servo mount, SITL-like serial ports: the bridge on the first, the world on the
/// second) and the world and camera following it. Returns the vehicle's, the world's and the
/// bridge's configs, written into `dir`.
pub fn split_sims_and_bridge(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let root = REPO_ROOT;
    let (serial0, serial1) = (free_port(), free_port());
    let text = std::fs::read_to_string(format!("{root}/deploy/scenarios/drop-20m.toml")).unwrap();
    let scenario = dir.join("drop-20m-ardupilot-mount.toml");
    std::fs::write(
        &scenario,
        format!("{text}\n[autopilot]\nmount = \"ardupilot_servo\"\n"),
    )
    .unwrap();
    let write = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let vehicle = write(
        "vehicle-sim.toml",
        format!(
            "scenario = \"{}\"\nrole = \"vehicle\"\nudp_send = \"\"\n\
             serial_ports = [\"127.0.0.1:{serial0}\", \"127.0.0.1:{serial1}\"]\n",
            scenario.display()
        ),
    );
    let world = write(
        "world-sim.toml",
        format!(
            "scenario = \"{}\"\nrole = \"world\"\n[external]\nconnection = \"tcpout:127.0.0.1:{serial1}\"\n",
            scenario.display()
        ),
    );
    let bridge = write(
        "autopilot.toml",
        format!("connection = \"tcpout:127.0.0.1:{serial0}\"\nreconnect_s = 0.2\n"),
    );
    (vehicle, world, bridge)
}

/// The first file to appear in `dir` (a service's log, say), waited for.
pub fn first_file_in(dir: &Path, timeout: Duration) -> Option<PathBuf> {
    wait_for(timeout, || {
        std::fs::read_dir(dir)
            .ok()
            .and_then(|mut d| d.next())
            .and_then(|e| e.ok())
            .map(|e| e.path())
    })
}

/// A SIL deploy of its own: the simulator and the pipeline under the supervisor, on `vehicle`,
/// with free MAVLink and Zenoh ports, the SIL planner (the demo operator key) and gateway, and
/// `extra` TOML appended (more services). Returns the deploy file and the Zenoh port.
pub fn sil_deploy(dir: &Path, vehicle: &str, extra: &str) -> (PathBuf, u16) {
    let root = REPO_ROOT;
    let zenoh = free_port();
    let (sim, bridge) = sim_and_bridge(dir, "");
    let gateway = dir.join("gateway.toml");
    let sil_gateway = std::fs::read_to_string(format!("{root}/deploy/sil/gateway.toml")).unwrap();
    std::fs::write(
        &gateway,
        sil_gateway.replace("tcp/127.0.0.1:7447", &format!("tcp/127.0.0.1:{zenoh}")),
    )
    .unwrap();
    let path = |p: &Path| Some(p.display().to_string());
    let planner = format!("{root}/deploy/sil/planner.toml");
    let services = [
        ("sim", "trackdrop-sim", path(&sim)),
        ("autopilot", "trackdrop-autopilot", path(&bridge)),
        ("detector", "trackdrop-detector", None),
        ("geolocator", "trackdrop-geolocator", None),
        ("fusion", "trackdrop-fusion", None),
        ("gimbal", "trackdrop-gimbal", None),
        ("planner", "trackdrop-planner", Some(planner)),
        ("gateway", "trackdrop-gateway", path(&gateway)),
    ]
    .iter()
    .map(|(name, binary, config)| {
        let config = config
            .as_ref()
            .map(|c| format!("config = \"{c}\"\n"))
            .unwrap_or_default();
        format!(
            "[[service]]\nname = \"{name}\"\nbinary = \"{binary}\"\nrestart = \"always\"\n{config}"
        )
    })
    .collect::<String>();
    let deploy = deploy_file(
        dir,
        vehicle,
        &format!("health_period_ms = 100\n[supervisor.zenoh]\nmode = \"router\"\nlisten = [\"tcp/127.0.0.1:{zenoh}\"]\nconnect = []\nmulticast_scouting = false\n"),
        &(services + extra),
    );
    (deploy, zenoh)
}

/// The SIL demo operator's private key, which deploy/sil/planner.toml trusts.
pub fn demo_operator_key() -> PathBuf {
    Path::new(REPO_ROOT).join("deploy/sil/operator-demo.key")
}

/// One HTTP/1.1 request to a server on this machine (the ground station's API): the status code
/// and the body. Enough for JSON APIs without a client crate.
pub fn http(method: &str, address: &str, path: &str, json: Option<&str>) -> (u16, String) {
    use std::io::{Read, Write};
    let mut stream = std::net::TcpStream::connect(address).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let body = json.unwrap_or("");
    let content = json
        .map(|_| "content-type: application/json\r\n")
        .unwrap_or("");
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nhost: {address}\r\nconnection: close\r\n{content}content-length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    let (head, body) = response.split_once("\r\n\r\n").expect("an HTTP response");
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .expect("a status code");
    (status, body.to_owned())
}

/// Runs `trackdrop ARGS...` to its end and says whether it succeeded; its output on failure.
pub fn trackdrop(args: &[&str]) -> std::process::Output {
    Command::new(bin("trackdrop")).args(args).output().unwrap()
}

/// The fleet's TLS files in `dir`, made as a user makes them: `trackdrop certs ca`, then
/// `trackdrop certs issue NAME --role ROLE --host HOST...` for each `(name, role, hosts)`.
pub fn make_certs(dir: &Path, issued: &[(&str, &str, &[&str])]) {
    let dir = dir.to_str().unwrap();
    let ca = trackdrop(&["certs", "ca", "--dir", dir]);
    assert!(ca.status.success(), "certs ca: {ca:?}");
    for (name, role, hosts) in issued {
        let mut args = vec!["certs", "issue", "--dir", dir, name, "--role", role];
        for host in *hosts {
            args.extend(["--host", host]);
        }
        let out = trackdrop(&args);
        assert!(out.status.success(), "{args:?}: {out:?}");
    }
}

/// A publisher on `bus` as a service's would be, its messages from "test".
pub fn test_outbox<M: trackdrop_messages::Message>(
    bus: &trackdrop_bus::ipc::IpcBus,
    topic: trackdrop_messages::Topic<M>,
) -> trackdrop_runtime::Outbox<
    <trackdrop_bus::ipc::IpcBus as trackdrop_bus::Transport>::Publisher<M>,
    M,
> {
    use trackdrop_bus::Transport;
    trackdrop_runtime::Outbox::new(
        bus.publisher(topic).unwrap(),
        trackdrop_messages::Name::new("test").unwrap(),
        trackdrop_runtime::SharedCounters::default(),
    )
}
