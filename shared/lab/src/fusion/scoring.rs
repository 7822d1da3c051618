//! How a filter is scored: error statistics of its primary track against the truth, the
//! error model's fit per decile, the raw errors' offset and scatter.

use nalgebra::Vector3;
use serde::Serialize;
use trackdrop_fusion::error_model::{ErrorModel, Features};
use trackdrop_fusion::tracker::{Tracker, TrackerConfig};
use trackdrop_fusion::{FilterSpec, TargetFilter};
use trackdrop_sim::observations::Simulated;

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Stats {
    pub mean_m: f64,
    pub max_m: f64,
    pub var_m2: f64,
}

pub(super) fn stats(errors: &[f64]) -> Stats {
    let n = errors.len().max(1) as f64;
    let mean = errors.iter().sum::<f64>() / n;
    Stats {
        mean_m: mean,
        max_m: errors.iter().copied().fold(0.0, f64::max),
        var_m2: errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n,
    }
}

/// A filter's primary track: (observation index, estimate, truth) at each observation while
/// there is a primary.
pub(super) type FilteredTrack = Vec<(usize, Vector3<f64>, Vector3<f64>)>;

/// The primary track's position at each observation, once there is one, with its truth.
pub(super) fn filtered_track(spec: FilterSpec, observations: &[Simulated]) -> FilteredTrack {
    let mut tracker = Tracker::new(TrackerConfig::default(), spec);
    let mut track = Vec::new();
    for (k, s) in observations.iter().enumerate() {
        tracker.observe(&s.observation);
        tracker.maintain(s.observation.stamp_ns);
        if let Some(primary) = tracker.primary(s.observation.stamp_ns) {
            let estimate = primary.filter.predicted_at(s.observation.stamp_ns);
            track.push((k, estimate, s.truth_ned_m));
        }
    }
    track
}

/// Errors of a filtered track against the truth.
pub(super) fn track_errors(track: &FilteredTrack) -> Vec<f64> {
    track
        .iter()
        .map(|(_, estimate, truth)| (estimate - truth).xy().norm())
        .collect()
}

/// What a filter is scored by in the tuning: its error where it has a primary track, and the
/// raw observation's error where it has none, so that losing the track never pays.
pub(super) fn scored_errors(track: &FilteredTrack, observations: &[Simulated]) -> Vec<f64> {
    let mut errors: Vec<f64> = observations.iter().map(|s| s.error_m).collect();
    for ((k, _, _), e) in track.iter().zip(track_errors(track)) {
        errors[*k] = e;
    }
    errors
}

/// The model predicts an error's expected size, so single errors scatter around it (a
/// Rayleigh-like spread of about half its mean); the means per decile of the estimate are what
/// it should meet.
pub(super) fn decile_deviation(model: &ErrorModel, samples: &[(Features, f64)]) -> f64 {
    let mut pairs: Vec<(f64, f64)> = samples
        .iter()
        .map(|(f, e)| (model.estimate(f), *e))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let chunk = pairs.len().div_ceil(10).max(1);
    let deviations: Vec<f64> = pairs
        .chunks(chunk)
        .map(|bin| {
            let n = bin.len() as f64;
            let (estimate, truth) = bin
                .iter()
                .fold((0.0, 0.0), |(a, b), (e, t)| (a + e / n, b + t / n));
            (estimate - truth).abs() / truth
        })
        .collect();
    deviations.iter().sum::<f64>() / deviations.len() as f64
}

/// The raw errors' mean, north and east, the rms of their scatter around it, and the rms of
/// the white part of that scatter, from successive differences (a white error's difference has
/// twice its variance; an error that drifts slowly hardly differs from the one before).
pub(super) fn offset_and_scatter(observations: &[Simulated]) -> ([f64; 2], f64, f64) {
    let n = observations.len().max(1) as f64;
    let error = |s: &Simulated| (s.observation.point_ned_m - s.truth_ned_m).xy();
    let mean = observations
        .iter()
        .map(error)
        .sum::<nalgebra::Vector2<f64>>()
        / n;
    let scatter = observations
        .iter()
        .map(|s| (error(s) - mean).norm_squared())
        .sum::<f64>()
        / n;
    let differences = observations
        .windows(2)
        .map(|pair| (error(&pair[1]) - error(&pair[0])).norm_squared())
        .sum::<f64>()
        / (n - 1.0).max(1.0);
    ([mean.x, mean.y], scatter.sqrt(), (differences / 2.0).sqrt())
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    use super::*;

    /// Observations of a target at the origin, off by `error(k)` north.
    fn off_by(error: impl Fn(usize) -> f64) -> Vec<Simulated> {
        (0..4000)
            .map(|k| Simulated {
                observation: trackdrop_fusion::Observation {
                    stamp_ns: k as u64 * 66_000_000,
                    point_ned_m: Vector3::new(error(k), 0.0, 0.0),
                    camera_ned_m: None,
                    features: Features::default(),
                },
                truth_ned_m: Vector3::zeros(),
                truth_velocity_ned_m_s: Vector3::zeros(),
                error_m: error(k).abs(),
            })
            .collect()
    }

    #[test]
    fn stats_are_the_mean_the_max_and_the_population_variance() {
        let s = stats(&[1.0, 2.0, 3.0, 6.0]);
        assert_eq!((s.mean_m, s.max_m, s.var_m2), (3.0, 6.0, 3.5));
    }

    #[test]
    fn the_white_part_of_the_scatter_is_what_changes_between_observations() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise: Vec<f64> = Normal::new(0.0, 0.3)
            .unwrap()
            .sample_iter(&mut rng)
            .take(4000)
            .collect();

        let (offset, scatter, white) = offset_and_scatter(&off_by(|k| 0.5 + noise[k]));
        assert!(
            (offset[0] - 0.5).abs() < 0.02 && offset[1] == 0.0,
            "{offset:?}"
        );
        assert!((scatter - 0.3).abs() < 0.02 && (white - 0.3).abs() < 0.02);

        // A slow drift of the same size (four whole periods of a sine of rms 0.3 m): all
        // scatter, hardly any of it white.
        let (offset, scatter, white) = offset_and_scatter(&off_by(|k| {
            0.3 * 2f64.sqrt() * (std::f64::consts::TAU * k as f64 / 1000.0).sin()
        }));
        assert!(offset[0].abs() < 1e-9, "{offset:?}");
        assert!((scatter - 0.3).abs() < 1e-6, "{scatter}");
        // Successive values differ by 2 A sin(pi / 1000) cos(..), A = 0.3 sqrt 2.
        let expected = 0.3 * 2f64.sqrt() * (std::f64::consts::PI / 1000.0).sin();
        assert!((white - expected).abs() < 1e-6, "{white} {expected}");
    }
}
