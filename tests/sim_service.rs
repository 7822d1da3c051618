//! The simulator service as the pipeline meets it: a pymavlink ground station (an
//! implementation nobody here wrote) drives it over real MAVLink bytes while the test reads its
//! camera frames and ground truth on the real iceoryx2 bus.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{FrameSubscriber, Subscriber, Transport};
use trackdrop_messages::{topics, Heartbeat, PayloadPhase, PixelEncoding, ServiceState};

fn scenario(name: &str) -> String {
    Path::new(REPO_ROOT)
        .join("deploy/scenarios")
        .join(format!("{name}.toml"))
        .display()
        .to_string()
}

fn sim_config(dir: &Path, tcp: u16, udp: u16) -> std::path::PathBuf {
    let path = dir.join("sim.toml");
    std::fs::write(
        &path,
        format!(
            "scenario = \"{}\"\ntcp_listen = \"127.0.0.1:{tcp}\"\nudp_send = \"127.0.0.1:{udp}\"\n",
            scenario("drop-20m")
        ),
    )
    .unwrap();
    path
}

#[test]
fn a_pymavlink_ground_station_flies_the_simulator_and_the_camera_streams_frames() {
    let _serial = serial();
    let vehicle = unique_vehicle("sim");
    let dir = tempfile::tempdir().unwrap();
    let (tcp, udp) = (free_port(), free_port());
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut frames = bus.frame_subscriber(topics::CAMERA_FRAME).unwrap();
    let mut truth = bus.subscriber(topics::SIM_TRUTH).unwrap();
    let _sim = Running::spawn(
        Command::new(bin("trackdrop-sim"))
            .args(["--vehicle", &vehicle, "--config"])
            .arg(sim_config(dir.path(), tcp, udp)),
    );

    let gcs = Command::new(python())
        .arg(peer_script("mavlink_gcs.py"))
        .args([tcp.to_string(), udp.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    // Frames while the ground station works: 640x480 BGR at the camera's 15 Hz, stamped with
    // increasing exposure times, the target's red somewhere in most of them.
    wait_for(GIVE_UP, || frames.try_recv_with(|_, _| ()).unwrap()).expect("a first frame");
    let start = Instant::now();
    let (mut count, mut last_stamp, mut with_target) = (0u32, 0u64, 0u32);
    while start.elapsed() < Duration::from_secs(4) {
        let got = frames
            .try_recv_with(|header, pixels| {
                assert_eq!((header.width_px, header.height_px), (640, 480));
                assert_eq!(header.encoding, PixelEncoding::Bgr8);
                let red = pixels
                    .chunks_exact(3)
                    .filter(|p| p[2] > 150 && p[1] < 90 && p[0] < 90)
                    .count();
                (header.header.stamp_ns, red)
            })
            .unwrap();
        match got {
            Some((stamp, red)) => {
                assert!(stamp > last_stamp, "exposure stamps increase");
                last_stamp = stamp;
                count += 1;
                with_target += u32::from(red > 20);
            }
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    // 15 Hz; two loaded cores may drop some frames (the simulator skips a late exposure), and
    // never add any.
    let rate = f64::from(count) / 4.0;
    assert!((7.0..=17.0).contains(&rate), "{rate} frames/s");
    assert!(
        with_target * 2 > count,
        "the target is in {with_target} of {count} frames"
    );

    let output = gcs.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "the ground station failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("ok: a command over UDP answered over UDP"),
        "{stdout}"
    );
    assert!(
        stdout.contains("ok: the companion's CAMERA_TRACKING_GEO_STATUS routed"),
        "{stdout}"
    );

    // The truth agrees with what the ground station was told and did.
    let mut latest = None;
    let deadline = Instant::now() + Duration::from_secs(3);
    while Instant::now() < deadline {
        while let Some(t) = truth.try_recv().unwrap() {
            latest = Some(t);
        }
        if latest.is_some_and(|t| t.payload == PayloadPhase::Landed) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let latest = latest.expect("truth on the bus");
    assert_eq!(
        latest.payload,
        PayloadPhase::Landed,
        "released by the gripper command"
    );
    assert!(latest.miss_m.is_finite() && latest.impact_at_ns > latest.released_at_ns);
    assert!((latest.gimbal_tilt_rad - 45f64.to_radians()).abs() < 0.02);
}

#[test]
fn a_busy_port_or_a_bad_scenario_is_a_clear_error_at_start() {
    let _serial = serial();
    let vehicle = unique_vehicle("simbad");
    let dir = tempfile::tempdir().unwrap();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let run = |config: &Path| {
        Command::new(bin("trackdrop-sim"))
            .args(["--vehicle", &vehicle, "--config"])
            .arg(config)
            .output()
            .unwrap()
    };
    let busy = run(&sim_config(dir.path(), port, free_port()));
    assert_eq!(busy.status.code(), Some(69), "unavailable");
    let said =
        String::from_utf8_lossy(&busy.stderr).to_string() + &String::from_utf8_lossy(&busy.stdout);
    assert!(said.contains("cannot listen for MAVLink on tcp"), "{said}");

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "scenario = \"/nonexistent/scenario.toml\"\n").unwrap();
    let missing = run(&bad);
    assert_eq!(missing.status.code(), Some(78), "a config error");
    let said = String::from_utf8_lossy(&missing.stderr).to_string()
        + &String::from_utf8_lossy(&missing.stdout);
    assert!(
        said.contains("cannot read scenario /nonexistent/scenario.toml"),
        "{said}"
    );
}

/// ArduPilot SITL serves one client per serial port, and so does the simulator's vehicle half:
/// a world pointed at a port another client holds hears nothing and says why; once that client
/// leaves, the port is the world's and it follows the vehicle.
#[test]
fn a_world_on_a_port_another_client_holds_says_so_then_follows_once_it_is_free() {
    let _serial = serial();
    let vehicle = unique_vehicle("world-port");
    let dir = tempfile::tempdir().unwrap();
    let (vehicle_half, world_half, _bridge) = split_sims_and_bridge(dir.path());
    let world_text = std::fs::read_to_string(&world_half).unwrap();
    let connection = world_text
        .lines()
        .find_map(|l| l.strip_prefix("connection = \""))
        .and_then(|l| l.strip_suffix('"'))
        .unwrap()
        .to_string();
    let address = connection.strip_prefix("tcpout:").unwrap().to_string();
    let bus = IpcBus::open(&vehicle, "test").unwrap();
    let mut heartbeats = bus.subscriber(topics::HEARTBEAT).unwrap();
    let _vehicle_half = named_service(
        "trackdrop-sim",
        &vehicle,
        Some("vehicle-sim"),
        Some(&vehicle_half),
    );
    // Someone else (a bridge on the wrong port, say) takes it first, and is served.
    let mut squatter = wait_for(GIVE_UP, || std::net::TcpStream::connect(&address).ok())
        .expect("the vehicle half's second port");
    squatter
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut first = [0u8; 1];
    std::io::Read::read_exact(&mut squatter, &mut first).expect("served MAVLink");
    assert_eq!(first[0], 0xFD, "a MAVLink 2 frame");

    let _world = named_service("trackdrop-sim", &vehicle, Some("world"), Some(&world_half));
    let world_state = |heartbeats: &mut <IpcBus as Transport>::Subscriber<Heartbeat>,
                       wanted: &dyn Fn(&Heartbeat) -> bool| {
        wait_for(Duration::from_secs(30), || {
            let mut seen = None;
            while let Some(h) = heartbeats.try_recv().unwrap() {
                if h.header.source.as_str() == "world" {
                    seen = Some(h);
                }
            }
            seen.filter(|h| wanted(h))
        })
    };
    // Said only after 5 s of silence on a connected port: a port that served two clients would
    // have had the world following by then.
    let unheard = format!("nothing from {connection} for 5 s: another client on its port?");
    let waiting = world_state(&mut heartbeats, &|h| {
        h.state == ServiceState::Degraded && h.reason.as_str() == unheard
    });
    assert!(waiting.is_some(), "the world never said the port is silent");

    drop(squatter);
    let following = world_state(&mut heartbeats, &|h| h.state == ServiceState::Running);
    let following = following.expect("the world follows once the port is free");
    assert_eq!(following.reason.as_str(), "");
}

/// An autopilot whose simulation runs faster than real time (SITL's `--speedup 4`) cannot be
/// followed, since the services stamp with this machine's clock: the world reads SIM_SPEEDUP
/// from a pymavlink SITL stand-in, refuses with a configuration error (the supervisor gives up
/// instead of restarting it) and says what to do.
#[test]
fn a_world_refuses_an_autopilot_that_simulates_faster_than_real_time() {
    let _serial = serial();
    let vehicle = unique_vehicle("world-speedup");
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let _peer = Running::spawn(
        Command::new(python())
            .arg(peer_script("sitl_parameters.py"))
            .arg(port.to_string())
            .args([
                "SIM_SPEEDUP=4",
                "SIM_WIND_SPD=0",
                "SIM_WIND_DIR=180",
                "SIM_WIND_DIR_Z=0",
                "SIM_WIND_TURB=0",
                "SIM_WIND_T=1",
            ]),
    );
    let config = dir.path().join("world.toml");
    std::fs::write(
        &config,
        format!(
            "scenario = \"{}\"\nrole = \"world\"\n[external]\nconnection = \"tcpout:127.0.0.1:{port}\"\n",
            scenario("ardupilot-sitl")
        ),
    )
    .unwrap();
    let log = dir.path().join("world.log");
    let mut world = Running::spawn(
        Command::new(bin("trackdrop-sim"))
            .args(["--vehicle", &vehicle, "--config"])
            .arg(&config)
            .stderr(std::fs::File::create(&log).unwrap()),
    );
    let status = world.wait_exit(Duration::from_secs(60));
    let stderr = std::fs::read_to_string(&log).unwrap();
    assert_eq!(status.and_then(|s| s.code()), Some(78), "{stderr}");
    assert!(
        stderr.contains("4 times real time") && stderr.contains("--speedup 1"),
        "{stderr}"
    );
}
