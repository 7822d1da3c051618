//! `trackdrop sim --fast` as a user runs it: the oracle's drop and rendered frames on disk that
//! an independent reader (OpenCV's Python wheel) decodes.

use std::process::Command;

use crate::common::*;

fn scenario(name: &str) -> String {
    format!("{}/deploy/scenarios/{name}.toml", REPO_ROOT)
}

#[test]
fn the_fast_drop_prints_its_miss_distance() {
    let out = Command::new(bin("trackdrop"))
        .args(["sim", "--fast", "--scenario", &scenario("drop-20m")])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let miss: f64 = stdout
        .lines()
        .find_map(|l| l.split("miss ").nth(1))
        .and_then(|m| m.trim_end_matches(" m").parse().ok())
        .unwrap_or_else(|| panic!("no miss in {stdout}"));
    assert!(miss < 0.5, "{stdout}");
    assert!(stdout.contains("x real time"), "{stdout}");
}

#[test]
fn rendered_frames_are_written_as_png_that_opencv_reads() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(bin("trackdrop"))
        .args([
            "sim",
            "--fast",
            "--render",
            "--every",
            "100",
            "--scenario",
            &scenario("test1"),
        ])
        .arg("--frames")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let first = dir.path().join("frame-00000.png");
    let shape = Command::new(python())
        .args([
            "-c",
            "import cv2, sys; print(cv2.imread(sys.argv[1]).shape)",
        ])
        .arg(&first)
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&shape.stdout).trim(),
        "(480, 640, 3)"
    );
    let files = std::fs::read_dir(dir.path()).unwrap().count();
    // 40 s at 15 Hz is 600 frames (601 if the last exposure falls on the end); every 100th kept.
    assert!((6..=7).contains(&files), "{files}");
}

#[test]
fn a_missing_scenario_is_a_clear_error() {
    let out = Command::new(bin("trackdrop"))
        .args(["sim", "--fast", "--scenario", "/nonexistent.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("cannot read scenario /nonexistent.toml"),
        "{stderr}"
    );
}

/// `trackdrop sim --follow` is the world beside an external autopilot: one whose wind weakens
/// with height (SITL's default SIM_WIND_T 0), read from a pymavlink SITL stand-in, is refused
/// with what to set, since the payload falls through a wind that is the same at every height.
#[test]
fn following_an_autopilot_whose_wind_changes_with_height_is_refused() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let _peer = Running::spawn(
        Command::new(python())
            .arg(peer_script("sitl_parameters.py"))
            .arg(port.to_string())
            .args([
                "SIM_SPEEDUP=1",
                "SIM_WIND_SPD=3",
                "SIM_WIND_DIR=270",
                "SIM_WIND_DIR_Z=0",
                "SIM_WIND_TURB=0",
                "SIM_WIND_T=0",
            ]),
    );
    let log = dir.path().join("sim.log");
    let mut sim = Running::spawn(
        Command::new(bin("trackdrop"))
            .args(["sim", "--scenario", &scenario("ardupilot-sitl")])
            .args(["--vehicle", &unique_vehicle("follow-cli")])
            .args(["--follow", &format!("tcpout:127.0.0.1:{port}")])
            .stderr(std::fs::File::create(&log).unwrap()),
    );
    let status = sim.wait_exit(std::time::Duration::from_secs(60));
    let stderr = std::fs::read_to_string(&log).unwrap();
    assert!(status.is_some_and(|s| !s.success()), "{status:?}: {stderr}");
    assert!(
        stderr.contains("the autopilot's wind changes with height (SIM_WIND_T 0)")
            && stderr.contains("set SIM_WIND_T 1"),
        "{stderr}"
    );
}
