//! Users' own logs, as `trackdrop fuse`, `fit-error-model` and `geolocate` read them, and the
//! recorder's flight logs, as `report`, `replay` and `fuse` read them.

use trackdrop_fusion::baselines::{AukfConfig, EkfConfig};
use trackdrop_fusion::dac_cv::DacCvConfig;
use trackdrop_fusion::dac_imm::DacImmConfig;
use trackdrop_fusion::error_model::{ErrorModel, ModelForm};
use trackdrop_fusion::filter::AdaptiveNoise;
use trackdrop_fusion::records::{self, Numbered};
use trackdrop_fusion::tracker::{Tracker, TrackerConfig};
use trackdrop_fusion::{FilterSpec, TargetFilter};
use trackdrop_geometry::request::{Cameras, Request};
use trackdrop_messages::{topics, Message};

fn filter(selector: u8) -> FilterSpec {
    let model = ErrorModel {
        form: ModelForm::Eq15,
        coefficients: [0.05, 0.02, 0.1, 0.5],
        floor_m: 0.1,
    };
    match selector % 7 {
        0 => FilterSpec::DacKf {
            model,
            adaptation: AdaptiveNoise::default(),
        },
        5 => FilterSpec::DacCv(DacCvConfig {
            model,
            ..DacCvConfig::default()
        }),
        6 => FilterSpec::DacImm(DacImmConfig {
            model,
            ..DacImmConfig::default()
        }),
        1 => FilterSpec::Kf {
            measurement_m2: 1.0,
            process_m2: 0.5,
        },
        2 => FilterSpec::ImprovedKf {
            sigma_at_reference_m: 1.0,
            reference_range_m: 100.0,
            process_m2: 0.5,
        },
        3 => FilterSpec::Ekf(EkfConfig::default()),
        _ => FilterSpec::Aukf(AukfConfig::default()),
    }
}

/// A selector byte (CSV or JSON lines; which filter), then the log. Every observation goes to
/// the tracker as `fuse` feeds it, every track it keeps stays finite, and the error samples go
/// to the least-squares fit as `fit-error-model` does.
pub fn fuse_records(data: &[u8]) {
    let Some((&selector, text)) = data.split_first() else {
        return;
    };
    let lines: Box<dyn Iterator<Item = Numbered>> = if selector & 1 == 0 {
        Box::new(records::json_lines(text))
    } else {
        Box::new(records::csv_rows(text))
    };
    let mut tracker = Tracker::new(TrackerConfig::default(), filter(selector >> 1));
    let mut samples = Vec::new();
    for (_, record) in lines {
        let Ok(record) = record else {
            continue;
        };
        if let Ok(observation) = record.observation() {
            tracker.observe(&observation);
            tracker.maintain(observation.stamp_ns);
            for track in tracker.tracks() {
                let (p, v) = (track.filter.position(), track.filter.velocity());
                assert!(
                    p.iter().chain(v.iter()).all(|x| x.is_finite()),
                    "track {} went non-finite after {observation:?}",
                    track.id
                );
            }
        }
        if let Ok(sample) = record.error_sample() {
            samples.push(sample);
        }
    }
    if let Ok((model, _)) = ErrorModel::fit(ModelForm::Eq15, &samples) {
        assert!(
            model.coefficients.iter().all(|c| c.is_finite()),
            "{model:?}"
        );
    }
}

/// JSON lines as `geolocate` reads them: a point it returns is finite and on the ground.
/// A request naming a calibration file is an error: the target reads no files.
pub fn geolocate_requests(data: &[u8]) {
    let mut cameras = Cameras::new(|_: &std::path::Path| {
        Err(std::io::Error::other("the fuzz target reads no files"))
    });
    for line in data.split(|b| *b == b'\n') {
        let Ok(request) = serde_json::from_slice::<Request>(line) else {
            continue;
        };
        let Ok(located) = request.locate(&mut cameras) else {
            continue;
        };
        let (p, camera) = (located.fix.point_ned_m, located.fix.camera_position_ned_m);
        assert!(p.iter().all(|x| x.is_finite()), "{located:?}");
        let ground = request.ground_down_m.unwrap_or(p.z);
        let scale = 1.0 + camera.abs().max() + located.fix.range_m + ground.abs();
        assert!(
            (p.z - ground).abs() <= 1e-9 * scale,
            "point {p:?} is not on the ground at {ground} m"
        );
    }
}

fn decodes<M: Message>(json: &[u8]) {
    let _ = trackdrop_record::decode::<M>(json);
}

/// An MCAP file, damaged or not, read to its end or its first damage, every record decoded as
/// its topic's type.
pub fn flight_log(data: &[u8]) {
    let reader = trackdrop_record::LogReader::from_bytes(data.to_vec());
    let _ = reader.for_each(|topic, _, _, json| {
        let decode: Option<fn(&[u8])> = match topic {
            t if t == topics::OBSERVATIONS.name() => {
                Some(decodes::<trackdrop_messages::Observation>)
            }
            t if t == topics::TRACKS.name() => Some(decodes::<trackdrop_messages::Tracks>),
            t if t == topics::UAV_STATE.name() => Some(decodes::<trackdrop_messages::UavState>),
            t if t == topics::SIM_TRUTH.name() => Some(decodes::<trackdrop_messages::SimTruth>),
            t if t == topics::RELEASE_PLAN.name() => {
                Some(decodes::<trackdrop_messages::ReleasePlan>)
            }
            t if t == topics::HEALTH.name() => Some(decodes::<trackdrop_messages::Health>),
            _ => None,
        };
        if let Some(decode) = decode {
            decode(json);
        }
    });
}
