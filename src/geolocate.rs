//! `trackdrop geolocate`: JSON lines in (one observation each), JSON lines out (a ground point
//! or an error object), for users' own logs. Schema: docs/geolocate.md.

use std::collections::HashMap;
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};
use serde::Deserialize;
use serde_json::{json, Value};
use trackdrop_geometry::calibration;
use trackdrop_geometry::frames::ned_from_body_euler;
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_geometry::ground::Ground;
use trackdrop_geometry::{CameraModel, Geolocator, GimbalJoints, Mount, Pose};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Gimbal {
    yaw_deg: f64,
    tilt_deg: f64,
    #[serde(default)]
    yaw_rate_deg_s: f64,
    #[serde(default)]
    tilt_rate_deg_s: f64,
}

#[derive(Deserialize)]
#[serde(untagged, deny_unknown_fields)]
enum Attitude {
    Euler {
        roll_deg: f64,
        pitch_deg: f64,
        yaw_deg: f64,
    },
    Quaternion {
        quaternion_wxyz: [f64; 4],
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Request {
    pixel: [f64; 2],
    image_size: Option<[u32; 2]>,
    /// The paper's eq 4 camera; or `calibration`, an OpenCV calibration file.
    focal_px: Option<f64>,
    calibration: Option<PathBuf>,
    gimbal: Gimbal,
    attitude: Attitude,
    position_ned_m: Option<[f64; 3]>,
    position_wgs84: Option<Wgs84>,
    home: Option<Wgs84>,
    ground_down_m: Option<f64>,
    ground_altitude_m: Option<f64>,
    #[serde(default)]
    velocity_ned_m_s: [f64; 3],
    #[serde(default)]
    body_rates_deg_s: [f64; 3],
    #[serde(default)]
    lever_arm_m: [f64; 3],
    #[serde(default)]
    mount_rpy_deg: [f64; 3],
    #[serde(default = "default_margin")]
    horizon_margin_deg: f64,
}

fn default_margin() -> f64 {
    2.0
}

/// Calibration files are read once per path.
#[derive(Default)]
struct Cameras(HashMap<(PathBuf, Option<[u32; 2]>), CameraModel>);

impl Cameras {
    fn get(&mut self, request: &Request) -> anyhow::Result<CameraModel> {
        match (&request.calibration, request.focal_px) {
            (Some(path), None) => {
                let key = (path.clone(), request.image_size);
                if let Some(camera) = self.0.get(&key) {
                    return Ok(*camera);
                }
                let size = request.image_size.map(|[w, h]| (w, h));
                let camera = calibration::load(path, size)?;
                self.0.insert(key, camera);
                Ok(camera)
            }
            (None, Some(f)) => {
                let [w, h] = request
                    .image_size
                    .context("`focal_px` needs `image_size`")?;
                Ok(CameraModel::ideal(f, w, h)?)
            }
            _ => anyhow::bail!("give exactly one of `focal_px` and `calibration`"),
        }
    }
}

fn locate(request: &Request, cameras: &mut Cameras) -> anyhow::Result<Value> {
    let home = request.home.map(Home);
    let position = match (request.position_ned_m, &request.position_wgs84) {
        (Some(p), None) => Vector3::from(p),
        (None, Some(wgs)) => home.context("`position_wgs84` needs `home`")?.to_ned(wgs),
        _ => anyhow::bail!("give exactly one of `position_ned_m` and `position_wgs84`"),
    };
    let ground_down_m = match (request.ground_down_m, request.ground_altitude_m) {
        (Some(d), None) => d,
        (None, Some(alt)) => {
            home.context("`ground_altitude_m` needs `home`")?
                .0
                .altitude_m
                - alt
        }
        _ => anyhow::bail!("give exactly one of `ground_down_m` and `ground_altitude_m`"),
    };
    let ned_from_body = match request.attitude {
        Attitude::Euler {
            roll_deg,
            pitch_deg,
            yaw_deg,
        } => ned_from_body_euler(
            roll_deg.to_radians(),
            pitch_deg.to_radians(),
            yaw_deg.to_radians(),
        ),
        Attitude::Quaternion {
            quaternion_wxyz: [w, x, y, z],
        } => {
            let q = Quaternion::new(w, x, y, z);
            anyhow::ensure!(
                q.norm() > 0.5 && q.norm() < 1.5,
                "quaternion of norm {} is not an attitude",
                q.norm()
            );
            UnitQuaternion::from_quaternion(q)
        }
    };
    let [mr, mp, my] = request.mount_rpy_deg.map(f64::to_radians);
    let geolocator = Geolocator {
        camera: cameras.get(request)?,
        mount: Mount {
            body_from_base: UnitQuaternion::from_euler_angles(mr, mp, my),
            lever_arm_in_body_m: Vector3::from(request.lever_arm_m),
        },
        ground: Ground::Flat {
            down_m: ground_down_m,
        },
        horizon_margin_rad: request.horizon_margin_deg.to_radians(),
    };
    let pose = Pose {
        position_ned_m: position,
        ned_from_body,
        velocity_ned_m_s: Vector3::from(request.velocity_ned_m_s),
        body_rates_rad_s: Vector3::from(request.body_rates_deg_s.map(f64::to_radians)),
        joints: GimbalJoints {
            yaw_rad: request.gimbal.yaw_deg.to_radians(),
            tilt_rad: request.gimbal.tilt_deg.to_radians(),
        },
        joint_rates_rad_s: (
            request.gimbal.yaw_rate_deg_s.to_radians(),
            request.gimbal.tilt_rate_deg_s.to_radians(),
        ),
    };
    let fix = geolocator.locate(Vector2::from(request.pixel), &pose)?;
    let p = fix.point_ned_m;
    let mut out = json!({
        "point_ned_m": [p.x, p.y, p.z],
        "range_m": fix.range_m,
        "features": {
            "pitch_rate_rad_s": fix.features.pitch_rate_rad_s,
            "gimbal_rate_rad_s": fix.features.gimbal_rate_rad_s,
            "height_m": fix.features.height_m,
            "los_elevation_rad": fix.features.los_elevation_rad,
            "ground_speed_m_s": fix.features.ground_speed_m_s,
        },
    });
    if let Some(home) = home {
        out["wgs84"] = serde_json::to_value(home.to_wgs84(&p))?;
    }
    Ok(out)
}

pub fn run(input: Option<PathBuf>) -> anyhow::Result<()> {
    let reader: Box<dyn BufRead> = match &input {
        Some(path) => Box::new(std::io::BufReader::new(
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?,
        )),
        None => Box::new(std::io::stdin().lock()),
    };
    let mut out = BufWriter::new(std::io::stdout().lock());
    let mut cameras = Cameras::default();
    for (index, line) in reader.lines().enumerate() {
        let line = line.context("cannot read the input")?;
        if line.trim().is_empty() {
            continue;
        }
        let result = serde_json::from_str::<Request>(&line)
            .map_err(anyhow::Error::from)
            .and_then(|request| locate(&request, &mut cameras));
        let mut record = result.unwrap_or_else(|e| json!({ "error": format!("{e:#}") }));
        record["line"] = json!(index + 1);
        writeln!(out, "{record}")?;
    }
    out.flush()?;
    Ok(())
}
