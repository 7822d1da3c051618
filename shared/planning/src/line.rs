//! The least-squares straight line through stamped samples of a vector, and the sliding
//! window of samples it is fitted to: the target's positions and the UAV's velocities alike.

use std::collections::VecDeque;

use nalgebra::Vector3;

/// The samples of the last `span`, oldest first, each stamped (ns).
pub(crate) struct Window<T = Vector3<f64>> {
    span_ns: u64,
    samples: VecDeque<(u64, T)>,
}

impl<T> Window<T> {
    pub fn new(span_s: f64) -> Self {
        Self {
            span_ns: (span_s.max(0.0) * 1e9) as u64,
            samples: VecDeque::new(),
        }
    }

    /// Takes a sample newer than the newest (the same one seen again, or an older one, adds
    /// nothing) and forgets those more than the span older than it; whether it took it.
    pub fn push(&mut self, stamp_ns: u64, value: T) -> bool {
        if self.samples.back().is_some_and(|(t, _)| *t >= stamp_ns) {
            return false;
        }
        self.samples.push_back((stamp_ns, value));
        while self
            .samples
            .front()
            .is_some_and(|(t, _)| stamp_ns - t > self.span_ns)
        {
            self.samples.pop_front();
        }
        true
    }

    pub fn clear(&mut self) {
        self.samples.clear();
    }

    pub fn samples(&self) -> &VecDeque<(u64, T)> {
        &self.samples
    }
}

pub(crate) struct Line {
    /// The first sample's stamp, from which `ts` count.
    pub t0_ns: u64,
    /// Each sample's time from the first, s.
    pub ts: Vec<f64>,
    pub mean_t: f64,
    pub mean: Vector3<f64>,
    pub slope: Vector3<f64>,
    /// Sum of the squared times from their mean.
    pub stt: f64,
}

impl Line {
    /// `None` if the samples all share one time (no line through them).
    pub fn through<'a>(
        samples: impl ExactSizeIterator<Item = &'a (u64, Vector3<f64>)> + Clone,
    ) -> Option<Self> {
        let n = samples.len();
        let t0_ns = samples.clone().next()?.0;
        let ts: Vec<f64> = samples
            .clone()
            .map(|(t, _)| (t - t0_ns) as f64 * 1e-9)
            .collect();
        let mean_t = ts.iter().sum::<f64>() / n as f64;
        let mean = samples.clone().map(|(_, p)| p).sum::<Vector3<f64>>() / n as f64;
        let stt: f64 = ts.iter().map(|t| (t - mean_t).powi(2)).sum();
        if stt <= 0.0 {
            return None;
        }
        let slope = samples
            .zip(&ts)
            .map(|((_, p), t)| (p - mean) * (t - mean_t))
            .sum::<Vector3<f64>>()
            / stt;
        Some(Self {
            t0_ns,
            ts,
            mean_t,
            mean,
            slope,
            stt,
        })
    }

    /// Time from the samples' mean time to `t_ns`, s.
    pub fn since_mean_s(&self, t_ns: u64) -> f64 {
        t_ns.saturating_sub(self.t0_ns) as f64 * 1e-9 - self.mean_t
    }

    pub fn at(&self, t_ns: u64) -> Vector3<f64> {
        self.mean + self.slope * self.since_mean_s(t_ns)
    }
}
