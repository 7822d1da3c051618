//! Algorithm 1: every observation goes to the nearest candidate within D_max, whose filter it
//! updates, or starts a new candidate. On top, what a tracker on a real vehicle needs:
//! confirmation after M hits within a time window, coasting, deletion after silence, a capacity,
//! the primary target as the most confirmed candidate, and a counted reason for every
//! observation it does not fuse.

use serde::{Deserialize, Serialize};
use trackdrop_config::{require, require_positive, Invalid};

use crate::filter::StepError;
use crate::Observation;
use crate::{AnyFilter, FilterSpec, TargetFilter};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// D_max of Algorithm 1: farther from every candidate's prediction, an observation starts
    /// a new candidate.
    pub association_distance_m: f64,
    /// M hits within `confirm_window_s` confirm a candidate.
    pub confirm_hits: u32,
    pub confirm_window_s: f64,
    /// A confirmed track without an update for this long is coasting (predicted only).
    pub coast_after_s: f64,
    /// Without an update for this long a candidate is deleted.
    pub delete_after_s: f64,
    pub max_tracks: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            association_distance_m: 5.0,
            confirm_hits: 3,
            confirm_window_s: 1.0,
            coast_after_s: 0.5,
            delete_after_s: 3.0,
            max_tracks: 8,
        }
    }
}

impl TrackerConfig {
    /// Says which value is out of its range.
    pub fn validate(&self) -> Result<(), Invalid> {
        require_positive(&[
            ("association_distance_m", self.association_distance_m),
            ("coast_after_s", self.coast_after_s),
        ])?;
        require(
            self.delete_after_s > self.coast_after_s,
            "delete_after_s",
            self.delete_after_s,
            "must be above coast_after_s",
        )?;
        require(
            self.max_tracks > 0,
            "max_tracks",
            self.max_tracks,
            "must be at least 1",
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Status {
    Tentative,
    Confirmed,
    Coasting,
}

#[derive(Debug, Clone)]
pub struct Track {
    pub id: u32,
    pub filter: AnyFilter,
    pub hits: u32,
    pub first_seen_ns: u64,
    confirmed: bool,
    recent_hits_ns: std::collections::VecDeque<u64>,
    /// Observations in a row that fell outside the gate although they were this track's nearest.
    gated_in_a_row: u32,
}

/// What happened to one observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    Fused {
        track: u32,
        nis: f64,
    },
    Started {
        track: u32,
    },
    /// The observation restarted the filter of an existing track, which keeps its id.
    Restarted {
        track: u32,
    },
    Rejected(Rejection),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    NotFinite,
    /// Not after the last observation of the track it belongs to.
    Stale,
    /// Near a track but outside its innovation gate.
    OutsideGate,
    /// A new candidate, but every slot holds a confirmed track.
    NoCapacity,
    /// The filter cannot use it (the EKF without the camera position).
    Unusable,
}

/// Counts of what the tracker did, for heartbeats and the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrackerCounters {
    pub fused: u64,
    pub started: u64,
    pub deleted: u64,
    pub not_finite: u64,
    pub stale: u64,
    pub outside_gate: u64,
    pub no_capacity: u64,
    /// Tracks whose filter was restarted after it gated out its own target too often.
    pub reinitialised: u64,
    /// Sum of the fused observations' NIS: `nis_sum / fused` near the measurement dimension
    /// means the filter's covariances match its errors.
    pub nis_sum: f64,
    pub unusable: u64,
}

/// Consecutive gate failures after which a track's filter is restarted.
pub const REINITIALISE_AFTER_GATED: u32 = 5;

impl TrackerCounters {
    pub fn mean_nis(&self) -> Option<f64> {
        (self.fused > 0).then(|| self.nis_sum / self.fused as f64)
    }
}

pub struct Tracker {
    config: TrackerConfig,
    spec: FilterSpec,
    tracks: Vec<Track>,
    next_id: u32,
    counters: TrackerCounters,
}

impl Tracker {
    pub fn new(config: TrackerConfig, spec: FilterSpec) -> Self {
        Self {
            config,
            spec,
            tracks: Vec::new(),
            next_id: 1,
            counters: TrackerCounters::default(),
        }
    }

    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    pub fn counters(&self) -> TrackerCounters {
        self.counters
    }

    pub fn status_of(&self, track: &Track, now_ns: u64) -> Status {
        let silent_s = now_ns.saturating_sub(track.filter.last_ns()) as f64 * 1e-9;
        if !track.confirmed {
            Status::Tentative
        } else if silent_s > self.config.coast_after_s {
            Status::Coasting
        } else {
            Status::Confirmed
        }
    }

    /// Algorithm 1 for one observation.
    pub fn observe(&mut self, observation: &Observation) -> Outcome {
        if !observation.point_ned_m.iter().all(|v| v.is_finite()) {
            return self.reject(Rejection::NotFinite);
        }
        let nearest = self
            .tracks
            .iter()
            .enumerate()
            .map(|(i, t)| {
                (
                    i,
                    (t.filter.predicted_at(observation.stamp_ns) - observation.point_ned_m)
                        .xy()
                        .norm(),
                )
            })
            .filter(|&(_, d)| d <= self.config.association_distance_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match nearest {
            Some((i, _)) => {
                let track = &mut self.tracks[i];
                match track.filter.step(observation) {
                    Ok(update) => {
                        track.gated_in_a_row = 0;
                        track.hits += 1;
                        track.recent_hits_ns.push_back(observation.stamp_ns);
                        let window_ns = (self.config.confirm_window_s * 1e9) as u64;
                        while track
                            .recent_hits_ns
                            .front()
                            .is_some_and(|&t| observation.stamp_ns - t > window_ns)
                        {
                            track.recent_hits_ns.pop_front();
                        }
                        if track.recent_hits_ns.len() as u32 >= self.config.confirm_hits {
                            track.confirmed = true;
                        }
                        self.counters.fused += 1;
                        self.counters.nis_sum += update.nis;
                        Outcome::Fused {
                            track: track.id,
                            nis: update.nis,
                        }
                    }
                    Err(StepError::OutOfOrder { .. }) => self.reject(Rejection::Stale),
                    Err(StepError::OutsideGate { .. }) => {
                        track.gated_in_a_row += 1;
                        // A filter that has drifted off its target (or become overconfident)
                        // would gate out every observation of it forever: start it afresh.
                        if track.gated_in_a_row >= REINITIALISE_AFTER_GATED {
                            self.refilter(i, observation);
                        }
                        self.reject(Rejection::OutsideGate)
                    }
                    Err(StepError::NotFinite) => self.reject(Rejection::NotFinite),
                    Err(StepError::NoCamera) => self.reject(Rejection::Unusable),
                }
            }
            None => match self.struggling_near(observation) {
                Some(i) => self.restart(i, observation),
                None => self.start(observation),
            },
        }
    }

    /// A track whose last observations gated out and whose estimate lies within D_max of this
    /// observation, though its prediction does not: a filter misled by a bad velocity (the
    /// first observations of a target made while the gimbal slewed onto it, in SIL) predicts
    /// away from its target, and each new observation would otherwise start a second track of
    /// the same target, with a new id the operator has not authorized.
    fn struggling_near(&self, observation: &Observation) -> Option<usize> {
        self.tracks
            .iter()
            .enumerate()
            .filter(|(_, t)| t.gated_in_a_row > 0)
            .map(|(i, t)| {
                let d = (t.filter.position() - observation.point_ned_m).xy().norm();
                (i, d)
            })
            .filter(|&(_, d)| d <= self.config.association_distance_m)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// Starts track `i`'s filter afresh at `observation`, keeping its id and its record;
    /// false if the observation cannot start a filter.
    fn refilter(&mut self, i: usize, observation: &Observation) -> bool {
        let Ok(filter) = self.spec.start(observation) else {
            return false;
        };
        let track = &mut self.tracks[i];
        track.filter = filter;
        track.gated_in_a_row = 0;
        self.counters.reinitialised += 1;
        true
    }

    /// Track `i` restarted on `observation`, which counts as one of its hits.
    fn restart(&mut self, i: usize, observation: &Observation) -> Outcome {
        if !self.refilter(i, observation) {
            return self.reject(Rejection::Unusable);
        }
        let track = &mut self.tracks[i];
        track.hits += 1;
        track.recent_hits_ns.push_back(observation.stamp_ns);
        Outcome::Restarted { track: track.id }
    }

    fn start(&mut self, observation: &Observation) -> Outcome {
        if self.tracks.len() >= self.config.max_tracks {
            // Make room by dropping the weakest unconfirmed candidate, never a confirmed track.
            let weakest = self
                .tracks
                .iter()
                .enumerate()
                .filter(|(_, t)| !t.confirmed)
                .min_by_key(|(_, t)| (t.hits, t.filter.last_ns()))
                .map(|(i, _)| i);
            match weakest {
                Some(i) => {
                    self.tracks.swap_remove(i);
                    self.counters.deleted += 1;
                }
                None => return self.reject(Rejection::NoCapacity),
            }
        }
        let filter = match self.spec.start(observation) {
            Ok(filter) => filter,
            Err(_) => return self.reject(Rejection::Unusable),
        };
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        let mut recent_hits_ns = std::collections::VecDeque::new();
        recent_hits_ns.push_back(observation.stamp_ns);
        self.tracks.push(Track {
            id,
            filter,
            hits: 1,
            first_seen_ns: observation.stamp_ns,
            confirmed: self.config.confirm_hits <= 1,
            recent_hits_ns,
            gated_in_a_row: 0,
        });
        self.counters.started += 1;
        Outcome::Started { track: id }
    }

    fn reject(&mut self, why: Rejection) -> Outcome {
        let counter = match why {
            Rejection::NotFinite => &mut self.counters.not_finite,
            Rejection::Stale => &mut self.counters.stale,
            Rejection::OutsideGate => &mut self.counters.outside_gate,
            Rejection::NoCapacity => &mut self.counters.no_capacity,
            Rejection::Unusable => &mut self.counters.unusable,
        };
        *counter += 1;
        Outcome::Rejected(why)
    }

    /// Deletes candidates silent for longer than `delete_after_s`; call it at the output rate.
    pub fn maintain(&mut self, now_ns: u64) {
        let limit_ns = (self.config.delete_after_s * 1e9) as u64;
        let before = self.tracks.len();
        self.tracks
            .retain(|t| now_ns.saturating_sub(t.filter.last_ns()) <= limit_ns);
        self.counters.deleted += (before - self.tracks.len()) as u64;
    }

    /// The fused target: the confirmed track with the most hits (the most recent on a tie).
    pub fn primary(&self, now_ns: u64) -> Option<&Track> {
        self.tracks
            .iter()
            .filter(|t| self.status_of(t, now_ns) != Status::Tentative)
            .max_by_key(|t| (t.hits, t.filter.last_ns()))
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::error_model::Features;

    fn at(t_s: f64, x: f64, y: f64) -> Observation {
        Observation {
            stamp_ns: (t_s * 1e9) as u64,
            point_ned_m: Vector3::new(x, y, 0.0),
            camera_ned_m: None,
            features: Features::default(),
        }
    }

    fn tracker() -> Tracker {
        Tracker::new(
            TrackerConfig::default(),
            FilterSpec::Kf {
                measurement_m2: 0.25,
                process_m2: 0.05,
            },
        )
    }

    #[test]
    fn two_targets_apart_make_two_tracks_and_each_observation_goes_to_the_nearest() {
        let mut t = tracker();
        assert_eq!(t.observe(&at(0.0, 0.0, 0.0)), Outcome::Started { track: 1 });
        assert_eq!(
            t.observe(&at(0.05, 30.0, 0.0)),
            Outcome::Started { track: 2 }
        );
        for k in 1..10 {
            let s = k as f64 * 0.1;
            assert!(matches!(
                t.observe(&at(s, 0.1, 0.0)),
                Outcome::Fused { track: 1, .. }
            ));
            assert!(matches!(
                t.observe(&at(s + 0.05, 30.2, 0.1)),
                Outcome::Fused { track: 2, .. }
            ));
        }
        assert_eq!(t.tracks().len(), 2);
    }

    #[test]
    fn a_candidate_is_confirmed_after_m_hits_within_the_window_and_coasts_when_silent() {
        let mut t = tracker();
        t.observe(&at(0.0, 0.0, 0.0));
        t.observe(&at(0.1, 0.0, 0.0));
        let now = (0.1 * 1e9) as u64;
        assert_eq!(t.status_of(&t.tracks()[0], now), Status::Tentative);
        assert!(
            t.primary(now).is_none(),
            "a tentative candidate is no target"
        );
        t.observe(&at(0.2, 0.0, 0.0));
        let now = (0.2 * 1e9) as u64;
        assert_eq!(t.status_of(&t.tracks()[0], now), Status::Confirmed);
        assert_eq!(t.primary(now).map(|p| p.id), Some(1));
        assert_eq!(
            t.status_of(&t.tracks()[0], now + 600_000_000),
            Status::Coasting
        );
    }

    #[test]
    fn hits_spread_wider_than_the_window_do_not_confirm() {
        let mut t = tracker();
        for k in 0..3 {
            t.observe(&at(k as f64 * 0.6, 0.0, 0.0));
        }
        assert_eq!(
            t.status_of(&t.tracks()[0], 1_200_000_000),
            Status::Tentative
        );
    }

    #[test]
    fn silent_candidates_are_deleted() {
        let mut t = tracker();
        t.observe(&at(0.0, 0.0, 0.0));
        t.maintain(2_000_000_000);
        assert_eq!(t.tracks().len(), 1);
        t.maintain(3_100_000_000);
        assert!(t.tracks().is_empty());
        assert_eq!(t.counters().deleted, 1);
    }

    #[test]
    fn a_track_that_gates_out_its_own_target_is_restarted() {
        let mut t = tracker();
        for k in 0..20 {
            t.observe(&at(k as f64 * 0.1, 0.0, 0.0));
        }
        // The target jumps 3 m (inside D_max, far outside the settled filter's gate).
        for k in 20..20 + REINITIALISE_AFTER_GATED {
            assert_eq!(
                t.observe(&at(k as f64 * 0.1, 3.0, 0.0)),
                Outcome::Rejected(Rejection::OutsideGate)
            );
        }
        assert_eq!(t.counters().reinitialised, 1);
        assert!(matches!(
            t.observe(&at(3.0, 3.0, 0.0)),
            Outcome::Fused { track: 1, .. }
        ));
        assert!((t.tracks()[0].filter.position().x - 3.0).abs() < 0.1);
    }

    /// The SIL's first track: observations made while the gimbal slewed gave it a velocity
    /// pointing away from the target; its prediction runs off, the target's observations gate
    /// out and then fall beyond D_max of the prediction, yet near the track's estimate. The
    /// track restarts on them and keeps its id instead of a second track being born.
    #[test]
    fn a_track_misled_by_its_velocity_restarts_in_place_instead_of_getting_a_twin() {
        let mut t = tracker();
        // Seen moving at -15 m/s in x for 0.4 s.
        for k in 0..5 {
            t.observe(&at(k as f64 * 0.1, -1.5 * k as f64, 0.0));
        }
        // The target is really standing near x = -6 m; the prediction leaves at 15 m/s.
        let mut outcomes = Vec::new();
        for k in 5..20 {
            outcomes.push(t.observe(&at(k as f64 * 0.1, -6.2, 0.0)));
        }
        assert!(
            outcomes
                .iter()
                .all(|o| !matches!(o, Outcome::Started { .. })),
            "{outcomes:?}"
        );
        assert!(
            outcomes.contains(&Outcome::Restarted { track: 1 }),
            "{outcomes:?}"
        );
        assert_eq!(t.tracks().len(), 1);
        assert!((t.tracks()[0].filter.position().x + 6.2).abs() < 0.2);
    }

    #[test]
    fn the_mean_nis_of_a_consistent_filter_is_near_the_measurement_dimension() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.5).unwrap();
        // Static target, the AUKF's R fixed at the true noise: E[NIS] is the measurement's 2 dof.
        // (The position filters are not consistent in this sense: eq 13's velocity input adds
        // prediction noise that no Q models; docs/fusion.md has the figure.)
        let spec = FilterSpec::Aukf(crate::baselines::AukfConfig {
            initial_measurement_m2: 0.25,
            acceleration_psd: 1e-6,
            forgetting: None,
        });
        let mut t = Tracker::new(TrackerConfig::default(), spec);
        for k in 0..4000 {
            t.observe(&at(
                k as f64 * 0.1,
                noise.sample(&mut rng),
                noise.sample(&mut rng),
            ));
        }
        let mean = t.counters().mean_nis().unwrap();
        assert!((mean - 2.0).abs() < 0.15, "{mean}");
    }

    #[test]
    fn bad_observations_are_counted_by_reason_and_not_fused() {
        let mut t = tracker();
        t.observe(&at(1.0, 0.0, 0.0));
        assert_eq!(
            t.observe(&at(2.0, f64::NAN, 0.0)),
            Outcome::Rejected(Rejection::NotFinite)
        );
        assert_eq!(
            t.observe(&at(0.5, 0.1, 0.0)),
            Outcome::Rejected(Rejection::Stale)
        );
        let c = t.counters();
        assert_eq!((c.not_finite, c.stale, c.fused), (1, 1, 0));
    }

    #[test]
    fn a_full_tracker_drops_its_weakest_candidate_but_never_a_confirmed_track() {
        let mut t = Tracker::new(
            TrackerConfig {
                max_tracks: 2,
                ..Default::default()
            },
            FilterSpec::Kf {
                measurement_m2: 0.25,
                process_m2: 0.05,
            },
        );
        for k in 0..3 {
            t.observe(&at(k as f64 * 0.1, 0.0, 0.0));
        }
        t.observe(&at(0.35, 50.0, 0.0));
        assert!(matches!(
            t.observe(&at(0.4, 100.0, 0.0)),
            Outcome::Started { .. }
        ));
        let ids: Vec<u32> = t.tracks().iter().map(|t| t.id).collect();
        assert!(ids.contains(&1) && !ids.contains(&2), "{ids:?}");
    }
}
