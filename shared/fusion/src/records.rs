//! The record format of `trackdrop fuse` and `trackdrop fit-error-model` (docs/fusion.md): one
//! observation per JSON line or CSV row, with the truth where the log has it. A bad record is
//! an error for that record only, so one broken line in a long flight log costs one line.

use std::io::{BufRead, Read};

use nalgebra::Vector3;
use serde::Deserialize;

use crate::error_model::Features;
use crate::Observation;

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Record {
    #[serde(default)]
    pub stamp_ns: Option<u64>,
    pub point_ned_m: Option<[f64; 3]>,
    pub features: Features,
    #[serde(default)]
    pub camera_ned_m: Option<[f64; 3]>,
    /// For fitting: the true position of the target at that time, or directly the error.
    #[serde(default)]
    pub truth_ned_m: Option<[f64; 3]>,
    #[serde(default)]
    pub error_m: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot read the log: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Csv(#[from] csv::Error),
    #[error("missing `{0}`")]
    Missing(&'static str),
    #[error("give `error_m`, or `point_ned_m` and `truth_ned_m`")]
    NoError,
}

impl Record {
    /// What the tracker takes.
    pub fn observation(&self) -> Result<Observation, RecordError> {
        Ok(Observation {
            stamp_ns: self.stamp_ns.ok_or(RecordError::Missing("stamp_ns"))?,
            point_ned_m: Vector3::from(
                self.point_ned_m
                    .ok_or(RecordError::Missing("point_ned_m"))?,
            ),
            camera_ned_m: self.camera_ned_m.map(Vector3::from),
            features: self.features,
        })
    }

    /// What the error-model fit takes: the features and the horizontal error.
    pub fn error_sample(&self) -> Result<(Features, f64), RecordError> {
        let error = match (self.error_m, self.point_ned_m, self.truth_ned_m) {
            (Some(e), _, _) => e,
            (None, Some(p), Some(t)) => (Vector3::from(p) - Vector3::from(t)).xy().norm(),
            _ => return Err(RecordError::NoError),
        };
        Ok((self.features, error))
    }
}

pub type Numbered = (usize, Result<Record, RecordError>);

/// One record per non-blank line, numbered by line.
pub fn json_lines<R: BufRead>(reader: R) -> impl Iterator<Item = Numbered> {
    reader
        .lines()
        .enumerate()
        .filter(|(_, l)| l.as_ref().map_or(true, |l| !l.trim().is_empty()))
        .map(|(i, l)| {
            let record = l
                .map_err(RecordError::from)
                .and_then(|l| Ok(serde_json::from_str::<Record>(&l)?));
            (i + 1, record)
        })
}

/// A CSV with a header row: the JSON fields flattened (`n,e,d` for the point, `camera_n,...` and
/// `truth_n,...` where present), numbered by line (the header is line 1).
pub fn csv_rows<R: Read>(reader: R) -> impl Iterator<Item = Numbered> {
    csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(reader)
        .into_deserialize::<CsvRow>()
        .enumerate()
        .map(|(i, row)| (i + 2, row.map(Record::from).map_err(RecordError::from)))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CsvRow {
    stamp_ns: Option<u64>,
    n: Option<f64>,
    e: Option<f64>,
    d: Option<f64>,
    camera_n: Option<f64>,
    camera_e: Option<f64>,
    camera_d: Option<f64>,
    truth_n: Option<f64>,
    truth_e: Option<f64>,
    truth_d: Option<f64>,
    error_m: Option<f64>,
    pitch_rate_rad_s: f64,
    gimbal_rate_rad_s: f64,
    height_m: f64,
    los_elevation_rad: f64,
    ground_speed_m_s: f64,
}

fn triple(n: Option<f64>, e: Option<f64>, d: Option<f64>) -> Option<[f64; 3]> {
    Some([n?, e?, d?])
}

impl From<CsvRow> for Record {
    fn from(r: CsvRow) -> Self {
        Record {
            stamp_ns: r.stamp_ns,
            point_ned_m: triple(r.n, r.e, r.d),
            camera_ned_m: triple(r.camera_n, r.camera_e, r.camera_d),
            truth_ned_m: triple(r.truth_n, r.truth_e, r.truth_d),
            error_m: r.error_m,
            features: Features {
                pitch_rate_rad_s: r.pitch_rate_rad_s,
                gimbal_rate_rad_s: r.gimbal_rate_rad_s,
                height_m: r.height_m,
                los_elevation_rad: r.los_elevation_rad,
                ground_speed_m_s: r.ground_speed_m_s,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FEATURES: &str = r#""features": {"pitch_rate_rad_s": 0.1, "gimbal_rate_rad_s": 0.2, "height_m": 80.0, "los_elevation_rad": 1.0, "ground_speed_m_s": 3.0}"#;

    #[test]
    fn csv_and_json_lines_read_the_same_record() {
        let json = format!(
            "\n{{\"stamp_ns\": 5, \"point_ned_m\": [1.0, 2.0, 0.0], \"truth_ned_m\": [4.0, 6.0, 0.0], {FEATURES}}}\n"
        );
        let csv = "stamp_ns,n,e,d,truth_n,truth_e,truth_d,pitch_rate_rad_s,gimbal_rate_rad_s,height_m,los_elevation_rad,ground_speed_m_s\n\
                   5, 1, 2, 0, 4, 6, 0, 0.1, 0.2, 80, 1, 3\n";
        let (json_line, from_json) = json_lines(json.as_bytes()).next().unwrap();
        let (csv_line, from_csv) = csv_rows(csv.as_bytes()).next().unwrap();
        let (from_json, from_csv) = (from_json.unwrap(), from_csv.unwrap());
        assert_eq!((json_line, csv_line), (2, 2));
        assert_eq!(from_json, from_csv);
        // A 3-4-5 triangle: the horizontal error is 5 m.
        assert_eq!(from_json.error_sample().unwrap().1, 5.0);
        assert_eq!(from_json.observation().unwrap().stamp_ns, 5);
    }

    #[test]
    fn a_bad_record_costs_only_its_line() {
        let text =
            format!("{{\"point_ned_m\": [1, 2, 0], {FEATURES}}}\nnot json\n{{{FEATURES}}}\n");
        let records: Vec<_> = json_lines(text.as_bytes()).collect();
        assert_eq!(records.len(), 3);
        let missing = records[0].1.as_ref().unwrap().observation().unwrap_err();
        assert!(missing.to_string().contains("stamp_ns"), "{missing}");
        assert!(records[1].1.is_err());
        let no_error = records[2].1.as_ref().unwrap().error_sample().unwrap_err();
        assert!(matches!(no_error, RecordError::NoError));
    }
}
