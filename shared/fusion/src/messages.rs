//! The bus's messages as the tracker takes them and gives them back: an `Observation` from the
//! geolocator into the filter's, the tracker's state into `Tracks`.

use nalgebra::Vector3;
use trackdrop_messages::{Observation, Track, TrackStatus, Tracks};

use crate::error_model::Features;
use crate::filter::DEFAULT_VELOCITY_WINDOW_S;
use crate::tracker::{Status, Tracker};
use crate::TargetFilter;

/// The bus message as the tracker takes it.
pub fn observation(o: &Observation) -> crate::Observation {
    let f = o.features;
    crate::Observation {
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
