//! OpenCV calibration files, as `cv::FileStorage` writes them after `calibrateCamera`
//! (YAML with `%YAML:1.0` and `!!opencv-matrix`, or JSON), into a [`CameraModel`].

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::{CameraError, CameraModel, Distortion};

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("cannot read calibration file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("calibration file {path} is not OpenCV YAML or JSON: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("calibration file {path}: {message}")]
    Content { path: PathBuf, message: String },
    #[error("calibration file {path}: {source}")]
    Camera {
        path: PathBuf,
        #[source]
        source: CameraError,
    },
}

const CAMERA_MATRIX_KEYS: [&str; 3] = ["camera_matrix", "cameraMatrix", "K"];
const DISTORTION_KEYS: [&str; 5] = [
    "distortion_coefficients",
    "dist_coeffs",
    "distCoeffs",
    "distortion",
    "D",
];

/// The calibration file at `path`, its text got from `read` (the caller's file system, or a
/// test's). `image_size` overrides (or supplies, when the file has none) the image size the
/// calibration was made at.
pub fn from_file(
    path: &Path,
    image_size: Option<(u32, u32)>,
    read: impl FnOnce(&Path) -> std::io::Result<String>,
) -> Result<CameraModel, CalibrationError> {
    let text = read(path).map_err(|source| CalibrationError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse(&text, image_size).map_err(|e| match e {
        ParseError::Syntax(message) => CalibrationError::Syntax {
            path: path.to_owned(),
            message,
        },
        ParseError::Content(message) => CalibrationError::Content {
            path: path.to_owned(),
            message,
        },
        ParseError::Camera(source) => CalibrationError::Camera {
            path: path.to_owned(),
            source,
        },
    })
}

#[derive(Debug)]
enum ParseError {
    Syntax(String),
    Content(String),
    Camera(CameraError),
}

fn document(text: &str) -> Result<Value, ParseError> {
    if text.trim_start().starts_with('{') {
        return serde_json::from_str(text).map_err(|e| ParseError::Syntax(e.to_string()));
    }
    // OpenCV writes a YAML 1.0 directive and a custom tag that YAML 1.2 parsers refuse; the
    // document underneath is plain YAML.
    let plain: String = text
        .lines()
        .filter(|line| !line.starts_with("%YAML"))
        .map(|line| {
            line.replace("!!opencv-matrix", "")
                .replace("!!opencv-nd-matrix", "")
        })
        .collect::<Vec<_>>()
        .join("\n");
    serde_yaml_ng::from_str(&plain).map_err(|e| ParseError::Syntax(e.to_string()))
}

fn matrix(doc: &Value, keys: &[&str]) -> Result<Option<Vec<f64>>, ParseError> {
    let Some((key, value)) = keys.iter().find_map(|k| doc.get(*k).map(|v| (*k, v))) else {
        return Ok(None);
    };
    let data = value.get("data").unwrap_or(value);
    let numbers = data
        .as_array()
        .ok_or_else(|| ParseError::Content(format!("`{key}` has no data list")))?
        .iter()
        .map(|v| {
            v.as_f64()
                .ok_or_else(|| ParseError::Content(format!("`{key}` holds a non-number: {v}")))
        })
        .collect::<Result<Vec<f64>, _>>()?;
    if let (Some(rows), Some(cols)) = (
        value.get("rows").and_then(Value::as_u64),
        value.get("cols").and_then(Value::as_u64),
    ) {
        if rows.checked_mul(cols) != Some(numbers.len() as u64) {
            return Err(ParseError::Content(format!(
                "`{key}` is {rows}x{cols} but holds {} numbers",
                numbers.len()
            )));
        }
    }
    Ok(Some(numbers))
}

fn parse(text: &str, image_size: Option<(u32, u32)>) -> Result<CameraModel, ParseError> {
    let doc = document(text)?;
    let k = matrix(&doc, &CAMERA_MATRIX_KEYS)?.ok_or_else(|| {
        ParseError::Content(format!(
            "no camera matrix (looked for {})",
            CAMERA_MATRIX_KEYS.join(", ")
        ))
    })?;
    if k.len() != 9 || k[1] != 0.0 || k[3] != 0.0 || k[6..] != [0.0, 0.0, 1.0] {
        return Err(ParseError::Content(format!(
            "the camera matrix must be 3x3 [fx 0 cx; 0 fy cy; 0 0 1], got {k:?}"
        )));
    }
    let distortion = Distortion::from_opencv(&matrix(&doc, &DISTORTION_KEYS)?.unwrap_or_default())
        .map_err(ParseError::Camera)?;
    let size_in_file = match (
        doc.get("image_width").and_then(Value::as_u64),
        doc.get("image_height").and_then(Value::as_u64),
    ) {
        (Some(w), Some(h)) => Some((w as u32, h as u32)),
        _ => None,
    };
    let calibrated = CameraModel {
        width_px: 0,
        height_px: 0,
        fx_px: k[0],
        fy_px: k[4],
        cx_px: k[2],
        cy_px: k[5],
        distortion,
    };
    let sized = |(width_px, height_px): (u32, u32)| {
        CameraModel {
            width_px,
            height_px,
            ..calibrated
        }
        .validated()
        .map_err(ParseError::Camera)
    };
    match (size_in_file, image_size) {
        (Some(size), None) | (None, Some(size)) => sized(size),
        (Some(from), Some(to)) => rescale(calibrated, from, to),
        (None, None) => Err(ParseError::Content(
            "no image_width/image_height: give the image size".into(),
        )),
    }
}

/// The same lens at another resolution of the same sensor (a 640x480 calibration used on a
/// 1280x960 stream): intrinsics scale with the image, pixel centres staying at integers. A
/// different aspect ratio means a crop, which no scaling can describe.
fn rescale(
    camera: CameraModel,
    (w0, h0): (u32, u32),
    (w1, h1): (u32, u32),
) -> Result<CameraModel, ParseError> {
    let (sx, sy) = (f64::from(w1) / f64::from(w0), f64::from(h1) / f64::from(h0));
    if (sx - sy).abs() > 1e-9 {
        return Err(ParseError::Content(format!(
            "calibrated at {w0}x{h0}, used at {w1}x{h1}: another aspect ratio is a crop, calibrate at that size"
        )));
    }
    CameraModel {
        width_px: w1,
        height_px: h1,
        fx_px: camera.fx_px * sx,
        fy_px: camera.fy_px * sy,
        cx_px: (camera.cx_px + 0.5) * sx - 0.5,
        cy_px: (camera.cy_px + 0.5) * sy - 0.5,
        ..camera
    }
    .validated()
    .map_err(ParseError::Camera)
}

#[cfg(test)]
mod tests {
    use super::*;

    // As OpenCV 4's calibration sample writes it.
    const OPENCV_YAML: &str = "%YAML:1.0
---
calibration_time: \"Sun Dec 13 10:00:00 2026\"
image_width: 640
image_height: 480
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 5.2e+02, 0., 3.225e+02, 0., 5.15e+02, 2.36e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -2.8e-01, 9.0e-02, 1.0e-03, -5.0e-04, -1.2e-02 ]
avg_reprojection_error: 0.21
";

    #[test]
    fn opencv_yaml_is_read() {
        let camera = parse(OPENCV_YAML, None).unwrap();
        assert_eq!((camera.width_px, camera.height_px), (640, 480));
        assert_eq!(
            (camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px),
            (520.0, 515.0, 322.5, 236.0)
        );
        assert_eq!(camera.distortion.k1, -0.28);
        assert_eq!(camera.distortion.k3, -0.012);
    }

    #[test]
    fn opencv_json_is_read() {
        let json = r#"{ "image_width": 1280, "image_height": 720,
            "camera_matrix": { "type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
                "data": [ 900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0 ] },
            "distortion_coefficients": { "type_id": "opencv-matrix", "rows": 1, "cols": 4, "dt": "d",
                "data": [ 0.1, -0.05, 0.0, 0.0 ] } }"#;
        let camera = parse(json, None).unwrap();
        assert_eq!(
            (camera.width_px, camera.fx_px, camera.distortion.k2),
            (1280, 900.0, -0.05)
        );
    }

    #[test]
    fn another_resolution_of_the_same_sensor_scales_the_intrinsics_and_a_crop_is_refused() {
        let doubled = parse(OPENCV_YAML, Some((1280, 960))).unwrap();
        assert_eq!((doubled.fx_px, doubled.fy_px), (1040.0, 1030.0));
        assert_eq!((doubled.cx_px, doubled.cy_px), (645.5, 472.5));
        let err = parse(OPENCV_YAML, Some((1280, 720))).unwrap_err();
        assert!(
            matches!(&err, ParseError::Content(m) if m.contains("crop")),
            "{err:?}"
        );
    }

    #[test]
    fn a_matrix_with_the_wrong_shape_is_refused_with_the_reason() {
        let broken = OPENCV_YAML.replace("rows: 1\n   cols: 5", "rows: 1\n   cols: 6");
        let err = parse(&broken, None).unwrap_err();
        assert!(
            matches!(&err, ParseError::Content(m) if m.contains("1x6")),
            "{err:?}"
        );
    }

    #[test]
    fn a_file_without_a_camera_matrix_says_what_it_looked_for() {
        let err = parse("image_width: 640\nimage_height: 480\n", None).unwrap_err();
        assert!(
            matches!(&err, ParseError::Content(m) if m.contains("camera_matrix")),
            "{err:?}"
        );
    }

    #[test]
    fn a_missing_file_names_its_path() {
        let err = from_file(Path::new("/nonexistent/cam.yaml"), None, |path| {
            std::fs::read_to_string(path)
        })
        .unwrap_err();
        assert!(err.to_string().contains("/nonexistent/cam.yaml"));
    }
}
