//! A campaign's endings added up: the impacts, the planner's predictions at release and the
//! refusals of the runs that did not release.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use trackdrop_ballistics::dispersion::{Dispersion, Spread};
use trackdrop_messages::RefusalReason;

use crate::campaign::Ending;

/// A campaign's endings, added up.
#[derive(Default)]
pub(crate) struct Outcomes {
    impacts: Vec<(f64, Vector3<f64>)>,
    predicted: Vec<Dispersion>,
    refusals: Vec<(RefusalReason, usize)>,
}

impl Outcomes {
    pub(crate) fn add(&mut self, ending: Ending) {
        match ending {
            Ending::Landed {
                miss_m,
                offset,
                predicted,
            } => {
                self.impacts.push((miss_m, offset));
                self.predicted.extend(predicted);
            }
            Ending::NoRelease(why) => match self.refusals.iter_mut().find(|(r, _)| *r == why) {
                Some((_, count)) => *count += 1,
                None => self.refusals.push((why, 1)),
            },
        }
    }

    /// Each impact's radial miss and offset from the target (NED).
    pub(crate) fn impacts(&self) -> &[(f64, Vector3<f64>)] {
        &self.impacts
    }

    pub(crate) fn released(&self) -> usize {
        self.impacts.len()
    }

    pub(crate) fn spread(&self) -> Option<Spread> {
        Spread::of(&self.impacts)
    }

    /// The medians of the planner's CEP50 and R95 at each release: what it expected the
    /// campaign's to be.
    pub(crate) fn predicted(&self) -> Option<Predicted> {
        let median = |of: fn(&Dispersion) -> f64| {
            let mut sorted: Vec<f64> = self.predicted.iter().map(of).collect();
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len();
            (n > 0).then(|| 0.5 * (sorted[(n - 1) / 2] + sorted[n / 2]))
        };
        Some(Predicted {
            cep50_m: median(|d| d.cep50_m)?,
            r95_m: median(|d| d.r95_m)?,
        })
    }

    /// Achieved CEP50 over the predicted one.
    pub(crate) fn cep50_ratio(&self) -> Option<f64> {
        Some(self.spread()?.dispersion.cep50_m / self.predicted()?.cep50_m)
    }

    /// The 90% interval of that ratio, by resampling the impacts 1000 times (a fixed seed,
    /// so the same campaign gives the same interval); the prediction is held as it is.
    pub(crate) fn cep50_ratio_interval(&self) -> Option<(f64, f64)> {
        let predicted = self.predicted()?.cep50_m;
        let n = self.impacts.len();
        if n < 2 {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let mut ratios: Vec<f64> = (0..1000)
            .map(|_| {
                let resampled = (0..n)
                    .map(|_| self.impacts[rng.gen_range(0..n)].0)
                    .collect();
                Dispersion::from_misses(resampled, Vector3::zeros()).cep50_m / predicted
            })
            .collect();
        ratios.sort_by(f64::total_cmp);
        Some((ratios[50], ratios[949]))
    }

    /// The figures a report gives of these endings.
    pub(crate) fn summary(self) -> Summary {
        Summary {
            released: self.released(),
            spread: self.spread(),
            predicted: self.predicted(),
            cep50_ratio: self.cep50_ratio(),
            cep50_ratio_interval: self.cep50_ratio_interval(),
            refusals: self.refusals,
        }
    }
}

/// What the planner predicted of a campaign's releases: the medians over them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Predicted {
    pub cep50_m: f64,
    pub r95_m: f64,
}

/// A campaign's (or a cell's) figures, as its report gives them.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub released: usize,
    /// Of the runs that released.
    #[serde(flatten)]
    pub spread: Option<Spread>,
    /// The planner's CEP50 and R95 at each release (medians), to hold against the achieved.
    pub predicted: Option<Predicted>,
    /// Achieved CEP50 over predicted, and its 90% bootstrap interval (the achieved resampled).
    pub cep50_ratio: Option<f64>,
    pub cep50_ratio_interval: Option<(f64, f64)>,
    /// The runs without a release, by the planner's last refusal.
    pub refusals: Vec<(RefusalReason, usize)>,
}
