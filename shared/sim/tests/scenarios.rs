//! Every scenario in deploy/scenarios loads, runs, and does what its comment says.

use std::path::{Path, PathBuf};

use trackdrop_sim::scenario::{run_scripted, Scenario};

fn scenarios() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 7, "{files:?}");
    files
}

fn load(name: &str) -> Scenario {
    Scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../deploy/scenarios/{name}.toml")),
    )
    .unwrap()
}

#[test]
fn every_scenario_loads_and_keeps_the_target_in_view() {
    for path in scenarios() {
        let scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let record = run_scripted(&scenario, 0.5);
        assert!(record.truth.len() > 10, "{}", scenario.name);
        // The look-at script keeps the target in the image (half the narrow field of view of
        // the 640x480, 500 px camera is 0.45 rad), even through nadir where the yaw joint has
        // to turn half a turn at its rate limit.
        for truth in record.truth.iter().skip(10) {
            let q = truth.vehicle.ned_from_body;
            let joints = trackdrop_geometry::frames::base_from_cam(truth.gimbal.angles);
            let axis = q * (joints * nalgebra::Vector3::z());
            let to_target = (truth.target_ned_m - truth.vehicle.position_ned_m).normalize();
            let off = axis.angle(&to_target);
            assert!(
                off < 0.4,
                "{} at {:.1} s: {off} rad off",
                scenario.name,
                truth.t_s
            );
        }
    }
}

#[test]
fn the_oracle_drop_lands_on_the_moving_target() {
    let record = run_scripted(&load("drop-20m"), 0.1);
    let impact = record.impact.expect("the oracle releases");
    // The oracle knows the truth but not the gusts after the release.
    assert!(impact.miss_m < 0.5, "{impact:?}");
    assert!((impact.release_point_ned_m.z + 20.0).abs() < 0.5);
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_does_not() {
    let scenario = load("test3");
    let bytes = |s: &Scenario| serde_json::to_vec(&run_scripted(s, 0.05)).unwrap();
    let first = bytes(&scenario);
    assert!(first == bytes(&scenario));
    let other = Scenario {
        seed: scenario.seed + 1,
        ..scenario.clone()
    };
    assert!(first != bytes(&other));
}

#[test]
fn a_bad_scenario_says_what_is_wrong() {
    let dir = tempfile_dir();
    let path = dir.join("bad.toml");
    let base = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/test1.toml"),
    )
    .unwrap();
    std::fs::write(
        &path,
        base.replace("duration_s = 40.0", "duration_s = -1.0"),
    )
    .unwrap();
    let error = Scenario::load(&path).unwrap_err().to_string();
    assert!(
        error.contains("duration_s: -1.0 must be a positive number"),
        "{error}"
    );
    std::fs::write(&path, base.replace("seed = 101", "seed = 101\nsped = 3")).unwrap();
    let error = Scenario::load(&path).unwrap_err().to_string();
    assert!(error.contains("unknown field `sped`"), "{error}");
    let missing = Scenario::load(&dir.join("absent.toml"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("cannot read scenario"), "{missing}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Values that would make the world unphysical or panic in it are refused by name, in the
/// file as a user wrote it.
#[test]
fn every_unphysical_value_is_refused_with_its_key() {
    // Its own folder: the other test removes the shared one when it ends.
    let dir = std::env::temp_dir().join(format!("trackdrop-sim-unphysical-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let read = |name: &str| {
        std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("../../deploy/scenarios/{name}.toml")),
        )
        .unwrap()
    };
    let cases = [
        (
            read("test3").replace(
                "radius_m = 15.0, speed_m_s = 2.0",
                "radius_m = 15.0, speed_m_s = -2.0",
            ),
            "world.target.motion.speed_m_s: -2.0 must be a positive number",
        ),
        (
            read("test2").replace("period_s = 8.0", "period_s = -8.0"),
            "world.target.motion.period_s: -8.0 must be a positive number",
        ),
        (
            read("test3").replace("gust_sigma_m_s = 1.0", "gust_sigma_m_s = -1.0"),
            "world.wind.gust_sigma_m_s: -1.0 must be 0 or more",
        ),
        (
            read("test1").replace(
                "[world]\n",
                "[world]\nvehicle = { max_vertical_speed_m_s = -2.0 }\n",
            ),
            "world.vehicle.max_vertical_speed_m_s: -2.0 must be a positive number",
        ),
    ];
    for (k, (text, expected)) in cases.iter().enumerate() {
        let path = dir.join(format!("case{k}.toml"));
        std::fs::write(&path, text).unwrap();
        let error = Scenario::load(&path).unwrap_err().to_string();
        assert!(error.contains(expected), "case {k}: {error}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

fn tempfile_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trackdrop-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
