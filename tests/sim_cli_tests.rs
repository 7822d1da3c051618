//! `trackdrop sim --fast` as a user runs it: the oracle's drop and rendered frames on disk that
//! an independent reader (OpenCV's Python wheel) decodes.

mod common;

use std::process::Command;

use common::*;

fn scenario(name: &str) -> String {
    format!(
        "{}/deploy/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    )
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
