//! `trackdrop fit-error-model` and `trackdrop fuse`: the fusion core on users' own logs, as JSON
//! lines, CSV or a recorded flight (MCAP) (docs/fusion.md).

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use nalgebra::Vector3;
use serde_json::json;
use trackdrop_fusion::baselines::{AukfConfig, EkfConfig};
use trackdrop_fusion::dac_cv::DacCvConfig;
use trackdrop_fusion::dac_imm::DacImmConfig;
use trackdrop_fusion::error_model::{ErrorModel, ModelForm};
use trackdrop_fusion::filter::AdaptiveNoise;
use trackdrop_fusion::records::{self, Record};
use trackdrop_fusion::tracker::{Outcome, Tracker, TrackerConfig};
use trackdrop_fusion::{FilterSpec, TargetFilter};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_messages::{topics, SimTruth};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FilterKind {
    /// The paper's data-driven adaptive-covariance KF (needs --model).
    DacKf,
    /// The constant-covariance KF baseline of Tab. 3.
    Kf,
    /// [17]: R from the observation's range and view angle.
    ImprovedKf,
    /// [9]: constant velocity, line-of-sight measurement (needs `camera_ned_m` per line).
    Ekf,
    /// [16]: unscented, with Sage-Husa measurement-noise adaptation.
    Aukf,
    /// Ours, not the paper's: the error estimate as R in a constant-velocity filter (needs
    /// --model).
    DacCv,
    /// Ours: DAC-CV's R in a quiet and a manoeuvring model, an IMM (needs --model).
    DacImm,
}

type Numbered = (usize, anyhow::Result<Record>);

/// The observations of a flight log (MCAP from the recorder), numbered in the geolocator's
/// order; with the simulator's truth in the log (SIL), each carries the target's true position
/// at its time, interpolated between truth samples, so the log feeds the error-model fit. Over
/// a `surveyed` stationary target (a real flight, the paper's static-target runs), each carries
/// its error instead: the ground distance from its fix to the surveyed point.
fn mcap_lines(
    path: &Path,
    surveyed: Option<Wgs84>,
) -> anyhow::Result<Box<dyn Iterator<Item = Numbered>>> {
    let reader = trackdrop_record::LogReader::open(path)?;
    let mut observations: Vec<(usize, anyhow::Result<trackdrop_messages::Observation>)> =
        Vec::new();
    let mut truth: Vec<(u64, Vector3<f64>)> = Vec::new();
    reader.for_each(|topic, _, _, json| {
        if topic == topics::OBSERVATIONS.name() {
            let number = observations.len() + 1;
            observations.push((
                number,
                trackdrop_record::decode(json).map_err(anyhow::Error::from),
            ));
        } else if topic == topics::SIM_TRUTH.name() {
            if let Ok(t) = trackdrop_record::decode::<SimTruth>(json) {
                truth.push((t.header.stamp_ns, Vector3::from(t.target_ned_m)));
            }
        }
    })?;
    truth.sort_by_key(|(ns, _)| *ns);
    let truth_at = move |ns: u64| -> Option<[f64; 3]> {
        let after = truth.partition_point(|(t, _)| *t < ns);
        let ((t0, p0), (t1, p1)) = (truth.get(after.checked_sub(1)?)?, truth.get(after)?);
        let f = (ns - t0) as f64 / (t1 - t0).max(1) as f64;
        Some((p0 + (p1 - p0) * f).into())
    };
    observations.sort_by_key(|(_, o)| o.as_ref().map_or(0, |o| o.header.seq));
    Ok(Box::new(observations.into_iter().map(
        move |(number, o)| {
            let line = o.map(|o| {
                let fused = trackdrop_fusion::messages::observation(&o);
                Record {
                    stamp_ns: Some(fused.stamp_ns),
                    point_ned_m: Some(fused.point_ned_m.into()),
                    camera_ned_m: fused.camera_ned_m.map(Into::into),
                    truth_ned_m: surveyed
                        .is_none()
                        .then(|| truth_at(fused.stamp_ns))
                        .flatten(),
                    error_m: surveyed.map(|target| ground_distance_m(&o, target)),
                    features: fused.features,
                }
            });
            (number, line)
        },
    )))
}

/// The ground distance from an observation's fix to `target` (its height aside).
fn ground_distance_m(o: &trackdrop_messages::Observation, target: Wgs84) -> f64 {
    let fix = Wgs84 {
        latitude_deg: o.latitude_deg,
        longitude_deg: o.longitude_deg,
        altitude_m: target.altitude_m,
    };
    Home(target).to_ned(&fix).xy().norm()
}

fn is_mcap(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

/// The records of a log: JSON lines, CSV with a header row (by the `.csv` extension) or a
/// flight log (`.mcap`), each with its number; a bad record is an error for that record only.
fn lines(path: &Path) -> anyhow::Result<Box<dyn Iterator<Item = Numbered>>> {
    if is_mcap(path) {
        return mcap_lines(path, None);
    }
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let anyhow =
        |(number, record): records::Numbered| (number, record.map_err(anyhow::Error::from));
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        return Ok(Box::new(records::csv_rows(file).map(anyhow)));
    }
    Ok(Box::new(
        records::json_lines(std::io::BufReader::new(file)).map(anyhow),
    ))
}

/// `LAT,LON` in degrees, as `--surveyed-target` takes them.
pub fn latitude_longitude(text: &str) -> Result<[f64; 2], String> {
    let parsed: Option<Vec<f64>> = text.split(',').map(|v| v.trim().parse().ok()).collect();
    match parsed.as_deref() {
        Some(&[lat, lon]) if lat.abs() <= 90.0 && lon.abs() <= 180.0 => Ok([lat, lon]),
        _ => Err(format!(
            "`{text}` is not LAT,LON in degrees (-90..90, -180..180)"
        )),
    }
}

/// Fits a model to `input`'s observations, scored against the truth it holds or, in a flight
/// log, against a `surveyed` stationary target's latitude and longitude.
pub fn fit(
    input: &Path,
    out: &Path,
    form: ModelForm,
    surveyed: Option<[f64; 2]>,
) -> anyhow::Result<()> {
    let records = match surveyed {
        None => lines(input)?,
        Some(_) if !is_mcap(input) => {
            anyhow::bail!(
                "--surveyed-target scores a flight log (.mcap); {} is not one",
                input.display()
            )
        }
        Some([latitude_deg, longitude_deg]) => {
            let target = Wgs84 {
                latitude_deg,
                longitude_deg,
                altitude_m: 0.0,
            };
            mcap_lines(input, Some(target))?
        }
    };
    let mut samples = Vec::new();
    for (number, line) in records {
        let sample = line.and_then(|line| Ok(line.error_sample()?));
        samples.push(sample.with_context(|| format!("{}:{number}", input.display()))?);
    }
    let (model, quality) = ErrorModel::fit(form, &samples)?;
    std::fs::write(out, serde_json::to_string_pretty(&model)? + "\n")
        .with_context(|| format!("cannot write {}", out.display()))?;
    let [a1, a2, a4, a5] = model.coefficients;
    println!(
        "error model ({form:?}) from {} samples, written to {}",
        quality.samples,
        out.display()
    );
    println!("  A'1 = {a1:.6}  A'2 = {a2:.6}  A4 = {a4:.6}  A5 = {a5:.6}");
    println!(
        "  R^2 = {:.4}, mean relative deviation |E^ - E| / E = {:.2}% (the paper reports 9.47%)",
        quality.r_squared,
        quality.mean_relative_deviation * 100.0
    );
    Ok(())
}

pub fn fuse(
    input: &Path,
    out: Option<PathBuf>,
    filter: FilterKind,
    model: Option<PathBuf>,
    measurement_m2: f64,
    process_m2: f64,
) -> anyhow::Result<()> {
    let read_model =
        |path: &std::path::Path| ErrorModel::from_file(path, trackdrop_runtime::read_text);
    let spec = match (filter, model) {
        (FilterKind::DacKf, Some(path)) => FilterSpec::DacKf {
            model: read_model(&path)?,
            adaptation: AdaptiveNoise::default(),
        },
        (FilterKind::DacCv, Some(path)) => FilterSpec::DacCv(DacCvConfig {
            model: read_model(&path)?,
            ..DacCvConfig::default()
        }),
        (FilterKind::DacImm, Some(path)) => FilterSpec::DacImm(DacImmConfig {
            model: read_model(&path)?,
            ..DacImmConfig::default()
        }),
        (FilterKind::DacKf | FilterKind::DacCv | FilterKind::DacImm, None) => {
            let name = clap::ValueEnum::to_possible_value(&filter)
                .map(|v| v.get_name().to_owned())
                .unwrap_or_default();
            anyhow::bail!("--filter {name} needs --model (from `trackdrop fit-error-model`)")
        }
        (FilterKind::Kf, _) => FilterSpec::Kf {
            measurement_m2,
            process_m2,
        },
        (FilterKind::ImprovedKf, _) => FilterSpec::ImprovedKf {
            sigma_at_reference_m: measurement_m2.sqrt(),
            reference_range_m: 100.0,
            process_m2,
        },
        (FilterKind::Ekf, _) => FilterSpec::Ekf(EkfConfig::default()),
        (FilterKind::Aukf, _) => FilterSpec::Aukf(AukfConfig {
            initial_measurement_m2: measurement_m2,
            ..Default::default()
        }),
    };
    let spec_name = spec.name();
    let mut tracker = Tracker::new(TrackerConfig::default(), spec);
    let mut writer: Box<dyn Write> = match &out {
        Some(path) => Box::new(BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot write {}", path.display()))?,
        )),
        None => Box::new(BufWriter::new(std::io::stdout().lock())),
    };
    for (number, line) in lines(input)? {
        let record = line.and_then(|line| {
            let observation = line.observation()?;
            let stamp_ns = observation.stamp_ns;
            let outcome = tracker.observe(&observation);
            tracker.maintain(stamp_ns);
            let primary = tracker.primary(stamp_ns).map(|t| {
                let (p, v) = (t.filter.position(), t.filter.velocity());
                json!({ "track": t.id, "position_ned_m": [p.x, p.y, p.z], "velocity_ned_m_s": [v.x, v.y, v.z], "hits": t.hits })
            });
            let outcome = match outcome {
                Outcome::Fused { track, nis } => json!({ "fused": track, "nis": nis }),
                Outcome::Started { track } => json!({ "started": track }),
                Outcome::Restarted { track } => json!({ "restarted": track }),
                Outcome::Rejected(why) => json!({ "rejected": format!("{why:?}") }),
            };
            Ok(json!({ "stamp_ns": stamp_ns, "outcome": outcome, "primary": primary }))
        });
        let mut record =
            record.unwrap_or_else(|e| json!({ "error": trackdrop_runtime::one_line(e.as_ref()) }));
        record["line"] = json!(number);
        writeln!(writer, "{record}")?;
    }
    writer.flush()?;
    let c = tracker.counters();
    eprintln!(
        "{}: fused {}, started {}, deleted {}, reinitialised {}; rejected: not finite {}, stale {}, outside gate {}, no capacity {}, unusable {}; mean NIS {}",
        spec_name,
        c.fused,
        c.started,
        c.deleted,
        c.reinitialised,
        c.not_finite,
        c.stale,
        c.outside_gate,
        c.no_capacity,
        c.unusable,
        c.mean_nis().map_or("-".to_owned(), |m| format!("{m:.2}"))
    );
    Ok(())
}
