//! Pose at the exposure time: attitude and gimbal angles interpolated from timestamped
//! histories at a frame's capture time (slerp for attitude, wrap-safe linear for angles).

use std::collections::VecDeque;

use nalgebra::UnitQuaternion;

use crate::frames::wrap_pi;
use crate::GimbalJoints;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HistoryError {
    #[error("no sample yet")]
    Empty,
    /// Asked for a time the history does not span: interpolating would be extrapolating.
    #[error("time {at_ns} ns is outside the history [{earliest_ns}, {latest_ns}] ns")]
    NotCovered {
        at_ns: u64,
        earliest_ns: u64,
        latest_ns: u64,
    },
    #[error("sample at {at_ns} ns is not after the last one ({last_ns} ns)")]
    OutOfOrder { at_ns: u64, last_ns: u64 },
}

/// Something that can be interpolated between two samples.
pub trait Interpolate: Copy {
    fn interpolate(&self, other: &Self, fraction: f64) -> Self;
}

impl Interpolate for UnitQuaternion<f64> {
    fn interpolate(&self, other: &Self, fraction: f64) -> Self {
        // Shortest path; falls back to nlerp for nearly opposite (or identical) attitudes.
        self.try_slerp(other, fraction, 1e-12)
            .unwrap_or_else(|| self.nlerp(other, fraction))
    }
}

impl Interpolate for GimbalJoints {
    fn interpolate(&self, other: &Self, fraction: f64) -> Self {
        GimbalJoints {
            yaw_rad: wrap_pi(self.yaw_rad + wrap_pi(other.yaw_rad - self.yaw_rad) * fraction),
            tilt_rad: self.tilt_rad + (other.tilt_rad - self.tilt_rad) * fraction,
        }
    }
}

/// A bounded, time-ordered history of samples.
#[derive(Debug, Clone)]
pub struct History<T> {
    samples: VecDeque<(u64, T)>,
    capacity: usize,
}

impl<T: Interpolate> History<T> {
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: VecDeque::with_capacity(capacity),
            capacity: capacity.max(2),
        }
    }

    /// Adds a sample; a time not after the last one is refused (the caller counts it stale).
    pub fn push(&mut self, at_ns: u64, value: T) -> Result<(), HistoryError> {
        if let Some(&(last_ns, _)) = self.samples.back() {
            if at_ns <= last_ns {
                return Err(HistoryError::OutOfOrder { at_ns, last_ns });
            }
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back((at_ns, value));
        Ok(())
    }

    /// The value at `at_ns`, interpolated between the samples around it.
    pub fn at(&self, at_ns: u64) -> Result<T, HistoryError> {
        let (&(earliest_ns, first), &(latest_ns, _)) =
            match (self.samples.front(), self.samples.back()) {
                (Some(f), Some(l)) => (f, l),
                _ => return Err(HistoryError::Empty),
            };
        if at_ns < earliest_ns || at_ns > latest_ns {
            return Err(HistoryError::NotCovered {
                at_ns,
                earliest_ns,
                latest_ns,
            });
        }
        if at_ns == earliest_ns {
            return Ok(first);
        }
        let after = self.samples.partition_point(|&(t, _)| t < at_ns);
        let (t1, v1) = self.samples[after];
        let (t0, v0) = self.samples[after - 1];
        Ok(v0.interpolate(&v1, (at_ns - t0) as f64 / (t1 - t0) as f64))
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    #[test]
    fn attitude_is_slerped_at_constant_rate() {
        let mut history = History::new(8);
        let yaw = |a: f64| UnitQuaternion::from_euler_angles(0.0, 0.0, a);
        history.push(1_000, yaw(0.0)).unwrap();
        history.push(2_000, yaw(1.0)).unwrap();
        let mid = history.at(1_250).unwrap();
        assert!(mid.angle_to(&yaw(0.25)) < 1e-12);
    }

    #[test]
    fn gimbal_yaw_interpolates_across_the_wrap() {
        let mut history = History::new(8);
        history
            .push(
                0,
                GimbalJoints {
                    yaw_rad: 3.1,
                    tilt_rad: 0.2,
                },
            )
            .unwrap();
        history
            .push(
                100,
                GimbalJoints {
                    yaw_rad: -3.1,
                    tilt_rad: 0.4,
                },
            )
            .unwrap();
        let mid = history.at(50).unwrap();
        assert!(
            (mid.yaw_rad.abs() - std::f64::consts::PI).abs() < 1e-12,
            "{mid:?}"
        );
        assert!((mid.tilt_rad - 0.3).abs() < 1e-12);
    }

    #[test]
    fn times_outside_the_history_and_out_of_order_samples_are_refused() {
        let mut history = History::new(3);
        assert_eq!(history.at(5), Err(HistoryError::Empty));
        for t in [10, 20, 30, 40] {
            history
                .push(
                    t,
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, t as f64 * 0.01)),
                )
                .unwrap();
        }
        assert_eq!(
            history.at(15),
            Err(HistoryError::NotCovered {
                at_ns: 15,
                earliest_ns: 20,
                latest_ns: 40
            })
        );
        assert_eq!(
            history.at(41),
            Err(HistoryError::NotCovered {
                at_ns: 41,
                earliest_ns: 20,
                latest_ns: 40
            })
        );
        assert_eq!(
            history.push(40, UnitQuaternion::identity()),
            Err(HistoryError::OutOfOrder {
                at_ns: 40,
                last_ns: 40
            })
        );
        assert!(history.at(40).is_ok());
    }
}
