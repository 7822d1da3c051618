//! `trackdrop geolocate`: JSON lines in (one observation each), JSON lines out (a ground point
//! or an error object), for users' own logs. Schema: docs/geolocate.md.

use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::{json, Value};
use trackdrop_geometry::request::{Cameras, Located, Request};

/// One output line: the ground point and the features the error model needs.
fn located<R: FnMut(&Path) -> std::io::Result<String>>(
    request: &Request,
    cameras: &mut Cameras<R>,
) -> anyhow::Result<Value> {
    let Located { fix, wgs84 } = request.locate(cameras)?;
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
    if let Some(wgs84) = wgs84 {
        out["wgs84"] = serde_json::to_value(wgs84)?;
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
    let mut cameras = Cameras::new(trackdrop_runtime::read_text);
    for (index, line) in reader.lines().enumerate() {
        let line = line.context("cannot read the input")?;
        if line.trim().is_empty() {
            continue;
        }
        let result = serde_json::from_str::<Request>(&line)
            .map_err(anyhow::Error::from)
            .and_then(|request| located(&request, &mut cameras));
        let mut record =
            result.unwrap_or_else(|e| json!({ "error": trackdrop_runtime::one_line(e.as_ref()) }));
        record["line"] = json!(index + 1);
        writeln!(out, "{record}")?;
    }
    out.flush()?;
    Ok(())
}
