//! The least-squares straight line through stamped samples of a vector, which both the
//! target's positions and the UAV's velocities are fitted with.

use nalgebra::Vector3;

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
