//! The fusion service: every observation through the configured filter and Algorithm 1's
//! tracker; the tracks, with the primary target, on `fusion/tracks` after every fused
//! observation and at least at `publish_rate_hz` (so consumers see a track coast and expire).

use std::path::PathBuf;
use std::time::Duration;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_fusion::error_model::{ErrorModel, Features};
use trackdrop_fusion::filter::{AdaptiveNoise, DEFAULT_VELOCITY_WINDOW_S};
use trackdrop_fusion::tracker::{Outcome, Rejection, Status, Tracker, TrackerConfig};
use trackdrop_fusion::{FilterSpec, TargetFilter};
use trackdrop_messages::{topics, Observation, ServiceState, Track, TrackStatus, Tracks};
use trackdrop_runtime::{ConfigError, RunError, ServiceConfig, ServiceNode};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    pub filter: FilterSpec,
    /// With a model from `trackdrop fit-error-model`, the filter is DAC-KF with it.
    pub error_model_file: Option<PathBuf>,
    pub tracker: TrackerConfig,
    pub publish_rate_hz: f64,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            filter: FilterSpec::Kf {
                measurement_m2: 0.25,
                process_m2: 0.05,
            },
            error_model_file: None,
            tracker: TrackerConfig::default(),
            publish_rate_hz: 20.0,
        }
    }
}

impl ServiceConfig for FusionConfig {
    fn validate(&self) -> Result<(), String> {
        if !(self.publish_rate_hz > 0.0 && self.publish_rate_hz <= 1000.0) {
            return Err(format!(
                "publish_rate_hz = {} is outside (0, 1000]",
                self.publish_rate_hz
            ));
        }
        self.filter.validate()?;
        let t = &self.tracker;
        if !(t.association_distance_m > 0.0
            && t.delete_after_s > t.coast_after_s
            && t.max_tracks > 0)
        {
            return Err("tracker: need association_distance_m > 0, delete_after_s > coast_after_s, max_tracks > 0".into());
        }
        Ok(())
    }
}

impl FusionConfig {
    pub fn spec(&self) -> Result<FilterSpec, RunError> {
        match &self.error_model_file {
            Some(path) => Ok(FilterSpec::DacKf {
                model: ErrorModel::load(path).map_err(|e| {
                    RunError::Config(ConfigError::Invalid {
                        path: Some(path.clone()),
                        message: e.to_string(),
                    })
                })?,
                adaptation: AdaptiveNoise::default(),
            }),
            None => Ok(self.filter),
        }
    }
}

/// The bus message as the tracker takes it.
pub fn observation(o: &Observation) -> trackdrop_fusion::Observation {
    let f = o.features;
    trackdrop_fusion::Observation {
        stamp_ns: o.header.stamp_ns,
        point_ned_m: o.point_ned_m.into(),
        camera_ned_m: Some(Vector3::from(o.camera_ned_m))
            .filter(|c| c.iter().all(|v| v.is_finite())),
        features: Features {
            pitch_rate_rad_s: f.pitch_rate_rad_s,
            gimbal_rate_rad_s: f.gimbal_rate_rad_s,
            height_m: f.height_m,
            los_elevation_rad: f.los_elevation_rad,
            ground_speed_m_s: f.ground_speed_m_s,
        },
    }
}

/// The tracker's state as a message at `now_ns`, after `observations_taken` observations.
pub fn tracks_message(tracker: &Tracker, now_ns: u64, observations_taken: u64) -> Tracks {
    let mut out = Tracks {
        observations_taken,
        ..Default::default()
    };
    for t in tracker.tracks() {
        let p = t.filter.position();
        let v = t.filter.velocity();
        let cov = t.filter.position_covariance();
        let status = match tracker.status_of(t, now_ns) {
            Status::Tentative => TrackStatus::Tentative,
            Status::Confirmed => TrackStatus::Confirmed,
            Status::Coasting => TrackStatus::Coasting,
        };
        let spread = (cov[(0, 0)] + cov[(1, 1)]).max(0.0).sqrt();
        let track = Track {
            id: t.id,
            status,
            position_ned_m: p.into(),
            velocity_ned_m_s: v.into(),
            position_cov_m2: std::array::from_fn(|i| cov[(i / 3, i % 3)]),
            // Eq 13's velocity is a difference of two states t_max apart: 2 P / t_max^2.
            velocity_cov_m2_s2: std::array::from_fn(|i| {
                2.0 * cov[(i / 3, i % 3)] / DEFAULT_VELOCITY_WINDOW_S.powi(2)
            }),
            // Half at a 0.5 m horizontal spread, and less while tentative or coasting.
            quality: ((1.0 / (1.0 + 2.0 * spread))
                * if status == TrackStatus::Confirmed {
                    1.0
                } else {
                    0.5
                }) as f32,
            hits: t.hits,
            first_seen_ns: t.first_seen_ns,
            last_update_ns: t.filter.last_ns(),
        };
        if out.tracks.push(track).is_err() {
            break;
        }
    }
    if let Some(primary) = tracker.primary(now_ns) {
        out.primary_id = primary.id;
        out.has_primary = true;
    }
    out
}

pub fn run<T: Transport>(node: &mut ServiceNode<T>, config: &FusionConfig) -> Result<(), RunError> {
    let spec = config.spec()?;
    tracing::info!(filter = spec.name(), "fusing");
    let mut tracker = Tracker::new(config.tracker, spec);
    let mut observations = node.subscriber(topics::OBSERVATIONS)?;
    let mut tracks = node.outbox(topics::TRACKS)?;
    let period_ns = (1e9 / config.publish_rate_hz) as u64;
    let mut next_publish_ns = node.now_ns();
    let mut taken = 0u64;
    node.set_state(ServiceState::Running)?;
    while !node.should_stop() {
        let counters = node.counters().clone();
        let mut fused = false;
        node.drain(&mut observations, |o| {
            taken += 1;
            match tracker.observe(&observation(&o)) {
                Outcome::Fused { .. } | Outcome::Started { .. } | Outcome::Restarted { .. } => {
                    fused = true
                }
                Outcome::Rejected(Rejection::Stale) => counters.stale(),
                Outcome::Rejected(why) => counters.reject(&format!("{why:?}")),
            }
        })?;
        let now = node.now_ns();
        if fused || now >= next_publish_ns {
            tracker.maintain(now);
            tracks.publish(now, tracks_message(&tracker, now, taken))?;
            next_publish_ns = now + period_ns;
        }
        node.keep_alive()?;
        let until = Duration::from_nanos(next_publish_ns.saturating_sub(node.now_ns()));
        node.wait(&[observations.waker()], until)?;
    }
    Ok(())
}
