//! The geometry core against implementations nobody here wrote: OpenCV's projectPoints and
//! undistortPoints (opencv-python) and pymap3d's WGS84, through `trackdrop geolocate` as a user
//! runs it.

use std::process::Command;

use crate::common::*;
use nalgebra::{Vector2, Vector3};
use serde_json::{json, Value};
use trackdrop_geometry::{CameraModel, Distortion};

fn python_check(mode: &str, request: &Value) -> Value {
    let output = output_with_stdin(
        Command::new(python())
            .arg(peer_script("geometry_check.py"))
            .arg(mode),
        request.to_string().as_bytes(),
    );
    assert!(output.status.success(), "the Python check failed");
    serde_json::from_slice(&output.stdout).unwrap()
}

const K: [f64; 9] = [520.0, 0.0, 322.5, 0.0, 515.0, 236.0, 0.0, 0.0, 1.0];
const D: [f64; 5] = [-0.28, 0.09, 0.001, -0.0005, -0.012];

#[test]
fn projection_and_undistortion_match_opencv() {
    let camera = CameraModel {
        width_px: 640,
        height_px: 480,
        fx_px: K[0],
        fy_px: K[4],
        cx_px: K[2],
        cy_px: K[5],
        distortion: Distortion::from_opencv(&D).unwrap(),
    };
    let points: Vec<[f64; 3]> = (0..60)
        .map(|i| {
            let a = i as f64 * 0.37;
            [
                0.6 * a.sin() * (i % 7) as f64 / 7.0,
                0.45 * a.cos() * (i % 5) as f64 / 5.0,
                1.0 + (i % 3) as f64,
            ]
        })
        .collect();
    let pixels: Vec<[f64; 2]> = (0..60)
        .map(|i| [5.0 + (i * 53 % 630) as f64, 5.0 + (i * 37 % 470) as f64])
        .collect();
    let answer = python_check(
        "opencv",
        &json!({ "camera_matrix": K, "distortion": D, "points_in_cam": points, "pixels": pixels }),
    );
    for (point, theirs) in points.iter().zip(answer["projected"].as_array().unwrap()) {
        let ours = camera.project(&Vector3::from(*point)).unwrap();
        let theirs = Vector2::new(theirs[0].as_f64().unwrap(), theirs[1].as_f64().unwrap());
        assert!(
            (ours - theirs).norm() < 1e-9,
            "{point:?}: {ours} vs OpenCV {theirs}"
        );
    }
    for (pixel, theirs) in pixels.iter().zip(answer["rays"].as_array().unwrap()) {
        let ray = camera.ray_in_cam(Vector2::from(*pixel)).unwrap();
        let ours = Vector2::new(ray.x / ray.z, ray.y / ray.z);
        let theirs = Vector2::new(theirs[0].as_f64().unwrap(), theirs[1].as_f64().unwrap());
        assert!(
            (ours - theirs).norm() < 1e-9,
            "{pixel:?}: {ours} vs OpenCV {theirs}"
        );
    }
}

#[test]
fn geolocate_answers_each_line_and_its_wgs84_matches_pymap3d() {
    let home = json!({ "latitude_deg": 47.397742, "longitude_deg": 8.545594, "altitude_m": 488.0 });
    let mut lines = Vec::new();
    for i in 0..20 {
        let f = i as f64;
        lines.push(json!({
            "pixel": [40.0 + 29.0 * f, 30.0 + 21.0 * f],
            "image_size": [640, 480],
            "focal_px": 500.0,
            "gimbal": { "yaw_deg": -60.0 + 7.0 * f, "tilt_deg": 5.0 + 2.0 * f },
            "attitude": { "roll_deg": 3.0 - f * 0.3, "pitch_deg": -4.0 + f * 0.4, "yaw_deg": 17.0 * f },
            "position_ned_m": [100.0 * f, -55.0 * f, -20.0 - 3.0 * f],
            "ground_down_m": 2.5,
            "home": home,
        }));
    }
    lines.push(json!({ "pixel": [1.0, 2.0] }));
    let input: String =
        lines.iter().map(|l| format!("{l}\n")).collect::<String>() + "{broken json\n";
    let output = output_with_stdin(
        Command::new(bin("trackdrop")).arg("geolocate"),
        input.as_bytes(),
    );
    assert!(output.status.success());
    let records: Vec<Value> = String::from_utf8(output.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 22, "one record per input line");
    assert!(records[20]["error"]
        .as_str()
        .unwrap()
        .contains("missing field"));
    assert!(records[21]["error"].is_string());
    assert_eq!(records[21]["line"], 22);

    let fixes: Vec<&Value> = records[..20]
        .iter()
        .filter(|r| r.get("point_ned_m").is_some())
        .collect();
    assert!(fixes.len() >= 15, "too many refusals: {records:?}");
    let points: Vec<&Value> = fixes.iter().map(|r| &r["point_ned_m"]).collect();
    let theirs = python_check("wgs84", &json!({ "home": home, "points_ned_m": points }));
    for (fix, theirs) in fixes.iter().zip(theirs["wgs84"].as_array().unwrap()) {
        assert!(
            (fix["point_ned_m"][2].as_f64().unwrap() - 2.5).abs() < 1e-9,
            "not on the ground: {fix}"
        );
        let ours = &fix["wgs84"];
        let d_lat = (ours["latitude_deg"].as_f64().unwrap() - theirs[0].as_f64().unwrap()).abs();
        let d_lon = (ours["longitude_deg"].as_f64().unwrap() - theirs[1].as_f64().unwrap()).abs();
        let d_alt = (ours["altitude_m"].as_f64().unwrap() - theirs[2].as_f64().unwrap()).abs();
        // 1e-9 degrees is about 0.1 mm.
        assert!(
            d_lat < 1e-9 && d_lon < 1e-9 && d_alt < 1e-4,
            "{ours} vs pymap3d {theirs}"
        );
    }
}
