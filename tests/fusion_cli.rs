//! `trackdrop fit-error-model` and `trackdrop fuse` as a user runs them on a log.

use std::process::Command;

use crate::common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::{json, Value};

fn features(rng: &mut ChaCha8Rng) -> Value {
    json!({
        "pitch_rate_rad_s": rng.gen_range(0.0..0.3),
        "gimbal_rate_rad_s": rng.gen_range(0.0..0.5),
        "height_m": 80.0,
        "los_elevation_rad": rng.gen_range(0.6..1.5),
        "ground_speed_m_s": rng.gen_range(0.0..5.0),
    })
}

fn fit_error_model(input: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    fit_error_model_with(input, out, &[])
}

fn fit_error_model_with(
    input: &std::path::Path,
    out: &std::path::Path,
    args: &[&str],
) -> std::process::Output {
    Command::new(bin("trackdrop"))
        .args(["fit-error-model", "--input"])
        .arg(input)
        .arg("--out")
        .arg(out)
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn a_model_fitted_from_a_log_drives_dac_kf_over_another_log() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // Errors that follow eq 15 with known coefficients, 3% noise.
    let truth = [0.02, 0.01, 0.03, 0.2];
    let training: String = (0..1500)
        .map(|_| {
            let f = features(&mut rng);
            let per_tan = 1.0 / f["los_elevation_rad"].as_f64().unwrap().tan();
            let h = f["height_m"].as_f64().unwrap();
            let e = truth[0] * f["pitch_rate_rad_s"].as_f64().unwrap() * h * per_tan
                + truth[1] * f["gimbal_rate_rad_s"].as_f64().unwrap() * h * per_tan
                + truth[2] * f["ground_speed_m_s"].as_f64().unwrap()
                + truth[3];
            format!(
                "{}\n",
                json!({ "features": f, "error_m": e * rng.gen_range(0.97..1.03) })
            )
        })
        .collect();
    let (data, model) = (
        dir.path().join("train.jsonl"),
        dir.path().join("model.json"),
    );
    std::fs::write(&data, training).unwrap();
    let fit = fit_error_model(&data, &model);
    assert!(
        fit.status.success(),
        "{}",
        String::from_utf8_lossy(&fit.stderr)
    );
    assert!(String::from_utf8_lossy(&fit.stdout).contains("mean relative deviation"));
    let fitted: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    for (got, want) in fitted["coefficients"].as_array().unwrap().iter().zip(truth) {
        assert!(
            (got.as_f64().unwrap() - want).abs() < 0.03 * want + 1e-3,
            "{fitted}"
        );
    }

    // A target at 1 m/s seen at 10 Hz with 0.5 m noise per axis.
    let noise = Normal::new(0.0, 0.5).unwrap();
    let mut raw_error = 0.0;
    let log: String = (0..300)
        .map(|k| {
            let t = k as f64 * 0.1;
            let (x, y) = (t, 5.0 + 0.2 * t);
            let (ox, oy) = (x + noise.sample(&mut rng), y + noise.sample(&mut rng));
            raw_error += ((ox - x).powi(2) + (oy - y).powi(2)).sqrt();
            format!("{}\n", json!({ "stamp_ns": (t * 1e9) as u64, "point_ned_m": [ox, oy, 0.0], "camera_ned_m": [t - 30.0, 0.0, -80.0], "features": features(&mut rng) }))
        })
        .collect();
    let observations = dir.path().join("obs.jsonl");
    std::fs::write(&observations, log).unwrap();
    let raw_mean = raw_error / 300.0;
    let mean_error = |filter: &str| -> f64 {
        let mut command = Command::new(bin("trackdrop"));
        command
            .args(["fuse", "--filter", filter, "--input"])
            .arg(&observations);
        if filter.starts_with("dac-") {
            command.arg("--model").arg(&model);
        }
        let fused = command.output().unwrap();
        assert!(
            fused.status.success(),
            "{filter}: {}",
            String::from_utf8_lossy(&fused.stderr)
        );
        let records: Vec<Value> = String::from_utf8(fused.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(records.len(), 300, "{filter}: one record per line");
        let settled: Vec<f64> = records[100..]
            .iter()
            .map(|r| {
                let t = r["stamp_ns"].as_f64().unwrap() * 1e-9;
                let p = &r["primary"]["position_ned_m"];
                ((p[0].as_f64().unwrap() - t).powi(2)
                    + (p[1].as_f64().unwrap() - 5.0 - 0.2 * t).powi(2))
                .sqrt()
            })
            .collect();
        settled.iter().sum::<f64>() / settled.len() as f64
    };
    // A sanity bound that fusion helps with eq 20's default constants; the Tab. 3 figures (with
    // tuned constants, on simulator data) are the fusion evaluation's job.
    let dac = mean_error("dac-kf");
    assert!(
        dac < 0.7 * raw_mean,
        "DAC-KF {dac:.3} m vs raw {raw_mean:.3} m"
    );
    for filter in ["kf", "improved-kf", "ekf", "aukf", "dac-cv", "dac-imm"] {
        let fused = mean_error(filter);
        assert!(
            fused < raw_mean,
            "{filter} {fused:.3} m vs raw {raw_mean:.3} m"
        );
    }
}

#[test]
fn dac_kf_without_a_model_is_refused_with_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("obs.jsonl");
    std::fs::write(&input, "").unwrap();
    let output = Command::new(bin("trackdrop"))
        .args(["fuse", "--input"])
        .arg(&input)
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("fit-error-model"));
}

#[test]
fn a_csv_log_fits_the_same_model_as_json_lines_and_a_bad_row_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut json_lines = String::new();
    let mut csv = String::from(
        "pitch_rate_rad_s,gimbal_rate_rad_s,height_m,los_elevation_rad,ground_speed_m_s,error_m\n",
    );
    for _ in 0..200 {
        let f = features(&mut rng);
        let e = 0.3
            + 0.1 * f["ground_speed_m_s"].as_f64().unwrap()
            + 0.05 * f["gimbal_rate_rad_s"].as_f64().unwrap() * 80.0
            + rng.gen_range(0.0..0.05);
        json_lines += &format!("{}\n", json!({ "features": f, "error_m": e }));
        csv += &format!(
            "{},{},{},{},{},{e}\n",
            f["pitch_rate_rad_s"],
            f["gimbal_rate_rad_s"],
            f["height_m"],
            f["los_elevation_rad"],
            f["ground_speed_m_s"]
        );
    }
    let fit = |name: &str, text: &str| {
        let (input, out) = (
            dir.path().join(name),
            dir.path().join(format!("{name}.model")),
        );
        std::fs::write(&input, text).unwrap();
        let output = fit_error_model(&input, &out);
        (output, std::fs::read_to_string(&out).unwrap_or_default())
    };
    let (from_json, json_model) = fit("log.jsonl", &json_lines);
    let (from_csv, csv_model) = fit("log.csv", &csv);
    assert!(
        from_json.status.success() && from_csv.status.success(),
        "{}",
        String::from_utf8_lossy(&from_csv.stderr)
    );
    // serde_json's default float parsing may round the last bit differently from CSV's.
    let coefficients = |text: &str| -> Vec<f64> {
        let model: Value = serde_json::from_str(text).unwrap();
        model["coefficients"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    for (a, b) in coefficients(&json_model)
        .iter()
        .zip(coefficients(&csv_model))
    {
        assert!(
            (a - b).abs() < 1e-12 * (1.0 + a.abs()),
            "{json_model} vs {csv_model}"
        );
    }

    let broken = csv.replacen("\n0.", "\nnot-a-number,", 2);
    let (output, _) = fit("broken.csv", &broken);
    assert!(!output.status.success());
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("broken.csv:"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn a_flight_log_over_a_surveyed_target_fits_the_model_its_errors_follow() {
    use trackdrop_geometry::geodesy::{Home, Wgs84};
    use trackdrop_messages::{topics, Header, Observation, PlatformFeatures};

    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("flight.mcap");
    let target = Wgs84 {
        latitude_deg: 47.397742,
        longitude_deg: 8.545594,
        altitude_m: 488.0,
    };
    let truth = [0.02, 0.01, 0.03, 0.2];
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut log = trackdrop_record::LogWriter::create(&log_path, 1 << 16).unwrap();
    for seq in 0..400u64 {
        let f = PlatformFeatures {
            pitch_rate_rad_s: rng.gen_range(0.0..0.3),
            gimbal_rate_rad_s: rng.gen_range(0.0..0.5),
            height_m: 80.0,
            los_elevation_rad: rng.gen_range(0.6..1.5),
            ground_speed_m_s: rng.gen_range(0.0..5.0),
        };
        let per_tan = 1.0 / f.los_elevation_rad.tan();
        let error_m = truth[0] * f.pitch_rate_rad_s * f.height_m * per_tan
            + truth[1] * f.gimbal_rate_rad_s * f.height_m * per_tan
            + truth[2] * f.ground_speed_m_s
            + truth[3];
        // The fix that far from the surveyed point, in any direction.
        let bearing: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
        let offset = nalgebra::Vector3::new(bearing.cos(), bearing.sin(), 0.0) * error_m;
        let fix = Home(target).to_wgs84(&offset);
        let observation = Observation {
            header: Header {
                stamp_ns: 1_000_000_000 + seq * 66_000_000,
                seq,
                ..Default::default()
            },
            latitude_deg: fix.latitude_deg,
            longitude_deg: fix.longitude_deg,
            altitude_amsl_m: fix.altitude_m,
            features: f,
            ..Default::default()
        };
        log.message(
            topics::OBSERVATIONS.name(),
            observation.header.stamp_ns,
            &observation,
        )
        .unwrap();
    }
    log.finish().unwrap();
    let model = dir.path().join("model.json");
    let surveyed = ["--surveyed-target", "47.397742,8.545594"];
    let output = fit_error_model_with(&log_path, &model, &surveyed);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let fitted: Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    for (k, want) in truth.iter().enumerate() {
        let got = fitted["coefficients"][k].as_f64().unwrap();
        assert!((got - want).abs() < 1e-4, "A[{k}] = {got}, wanted {want}");
    }
    // The flag is for flight logs: a JSON lines log is refused, and says why.
    let jsonl = dir.path().join("obs.jsonl");
    std::fs::write(&jsonl, "").unwrap();
    let refused = fit_error_model_with(&jsonl, &model, &surveyed);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("flight log"));
}
