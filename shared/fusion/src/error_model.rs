//! The observation error as a function of the platform state (paper eqs 15-19).
//!
//! Eq 15: `E = A3 (A1 w_p + A2 w_g) h / tan(alpha) + A4 v + A5`, linear in
//! `[w_p h / tan(alpha), w_g h / tan(alpha), v, 1]` once A1 A3 and A2 A3 are merged (eq 17-18).
//! Eq 16 drops the height from the gimbal term; it is offered as [`ModelForm::Eq16`].

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The platform-state features of one observation, as the geolocator computes them.
pub use trackdrop_geometry::features::Features;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelForm {
    /// `[w_p h / tan a, w_g h / tan a, v, 1]`: eq 15 made linear (the design brief's reading).
    #[default]
    Eq15,
    /// `[w_p h / tan a, w_g / tan a, v, 1]`: eq 16 as printed.
    Eq16,
}

impl ModelForm {
    /// The regressors of one observation.
    pub fn regressors(self, f: &Features) -> [f64; 4] {
        let per_tan = 1.0 / f.los_elevation_rad.tan();
        let gimbal_scale = match self {
            ModelForm::Eq15 => f.height_m,
            ModelForm::Eq16 => 1.0,
        };
        [
            f.pitch_rate_rad_s * f.height_m * per_tan,
            f.gimbal_rate_rad_s * gimbal_scale * per_tan,
            f.ground_speed_m_s,
            1.0,
        ]
    }
}

/// A fitted model, small enough to save as JSON next to a deploy file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorModel {
    pub form: ModelForm,
    /// A'_1, A'_2, A_4, A_5.
    pub coefficients: [f64; 4],
    /// Estimates are kept at or above this, m: a model must never claim a perfect observation.
    pub floor_m: f64,
}

/// How well a model explains a data set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitQuality {
    pub samples: usize,
    pub r_squared: f64,
    /// Mean of |estimated - true| / true: the paper's 9.47%.
    pub mean_relative_deviation: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{0} samples, need at least 8 to fit 4 coefficients")]
    TooFew(usize),
    #[error("sample {index} is not finite (features or error)")]
    NotFinite { index: usize },
    /// The regressors do not vary independently (e.g. the gimbal never moved), so the
    /// coefficients are not determined: collect data over the whole envelope.
    #[error(
        "the data do not determine the coefficients (condition number {condition:.1e}); {hint}"
    )]
    Degenerate { condition: f64, hint: String },
}

/// A model file (JSON, as `trackdrop fit-error-model` writes it) that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    #[error("cannot read error model {path}: {source}")]
    Read {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an error model: {source}")]
    Parse {
        path: std::path::PathBuf,
        source: serde_json::Error,
    },
}

impl ErrorModel {
    /// The model file at `path` that `trackdrop fit-error-model` wrote, its text got from
    /// `read` (the caller's file system, or a test's).
    pub fn from_file(
        path: &std::path::Path,
        read: impl FnOnce(&std::path::Path) -> std::io::Result<String>,
    ) -> Result<Self, ModelFileError> {
        let text = read(path).map_err(|source| ModelFileError::Read {
            path: path.into(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|source| ModelFileError::Parse {
            path: path.into(),
            source,
        })
    }

    /// Eq 19: least squares over `(features, true error)` samples, by SVD.
    pub fn fit(
        form: ModelForm,
        samples: &[(Features, f64)],
    ) -> Result<(Self, FitQuality), FitError> {
        if samples.len() < 8 {
            return Err(FitError::TooFew(samples.len()));
        }
        let rows: Vec<[f64; 4]> = samples.iter().map(|(f, _)| form.regressors(f)).collect();
        for (index, (row, (_, e))) in rows.iter().zip(samples).enumerate() {
            if !row.iter().chain([e]).all(|v| v.is_finite()) {
                return Err(FitError::NotFinite { index });
            }
        }
        let a = DMatrix::from_fn(rows.len(), 4, |i, j| rows[i][j]);
        let b = DVector::from_iterator(samples.len(), samples.iter().map(|(_, e)| *e));
        // Scale columns to unit norm so the condition number speaks of the data, not units.
        let norms: Vec<f64> = (0..4).map(|j| a.column(j).norm().max(1e-300)).collect();
        let scaled = DMatrix::from_fn(a.nrows(), 4, |i, j| a[(i, j)] / norms[j]);
        let svd = scaled.clone().svd(true, true);
        let (max, min) = (svd.singular_values.max(), svd.singular_values.min());
        let condition = if min > 0.0 { max / min } else { f64::INFINITY };
        if condition > 1e8 {
            let names = ["w_p h/tan(alpha)", "w_g h/tan(alpha)", "v", "1"];
            let flat: Vec<&str> = (0..4)
                .filter(|&j| a.column(j).amax() == 0.0)
                .map(|j| names[j])
                .collect();
            let hint = if flat.is_empty() {
                "two regressors move together".to_owned()
            } else {
                format!("always zero: {}", flat.join(", "))
            };
            return Err(FitError::Degenerate { condition, hint });
        }
        let solution = svd.solve(&b, 1e-12).expect("SVD with U and V computed");
        let coefficients = [0, 1, 2, 3].map(|j| solution[j] / norms[j]);
        let model = ErrorModel {
            form,
            coefficients,
            floor_m: 0.05,
        };
        let quality = model.quality(samples);
        Ok((model, quality))
    }

    /// The model of a DAC filter configured without one (neither inline nor by the fusion
    /// config's `error_model_file`): 0.3 m whatever the conditions, a placeholder that needs
    /// fitting for real use.
    pub fn unfitted() -> Self {
        Self::constant(0.3)
    }

    /// The same estimate `error_m` for every observation: what a filter that needs a model
    /// runs with before one is fitted.
    pub fn constant(error_m: f64) -> Self {
        Self {
            form: ModelForm::Eq15,
            coefficients: [0.0, 0.0, 0.0, error_m],
            floor_m: 0.05,
        }
    }

    /// Eq 15 (or 16): the expected error of an observation, never below the floor.
    pub fn estimate(&self, features: &Features) -> f64 {
        let r = self.form.regressors(features);
        let e: f64 = r.iter().zip(&self.coefficients).map(|(x, a)| x * a).sum();
        if e.is_finite() {
            e.max(self.floor_m)
        } else {
            f64::INFINITY
        }
    }

    pub fn quality(&self, samples: &[(Features, f64)]) -> FitQuality {
        let n = samples.len().max(1) as f64;
        let mean = samples.iter().map(|(_, e)| e).sum::<f64>() / n;
        let (mut residual, mut total, mut relative) = (0.0, 0.0, 0.0);
        for (f, e) in samples {
            let estimate = self.estimate(f);
            residual += (estimate - e).powi(2);
            total += (e - mean).powi(2);
            relative += (estimate - e).abs() / e.abs().max(1e-9);
        }
        FitQuality {
            samples: samples.len(),
            r_squared: if total > 0.0 {
                1.0 - residual / total
            } else {
                f64::NAN
            },
            mean_relative_deviation: relative / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn features(rng: &mut ChaCha8Rng) -> Features {
        Features {
            pitch_rate_rad_s: rng.gen_range(0.0..0.3),
            gimbal_rate_rad_s: rng.gen_range(0.0..0.5),
            height_m: 80.0,
            los_elevation_rad: rng.gen_range(0.6..1.5),
            ground_speed_m_s: rng.gen_range(0.0..5.0),
        }
    }

    #[test]
    fn the_fit_recovers_known_coefficients_from_noisy_data() {
        let truth = ErrorModel {
            form: ModelForm::Eq15,
            coefficients: [0.02, 0.01, 0.03, 0.2],
            floor_m: 0.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let samples: Vec<(Features, f64)> = (0..2000)
            .map(|_| {
                let f = features(&mut rng);
                (
                    f,
                    truth.estimate(&f) * (1.0 + 0.02 * rng.gen_range(-1.0..1.0)),
                )
            })
            .collect();
        let (fitted, quality) = ErrorModel::fit(ModelForm::Eq15, &samples).unwrap();
        for (got, want) in fitted.coefficients.iter().zip(truth.coefficients) {
            assert!(
                (got - want).abs() < 0.02 * want.abs() + 1e-3,
                "{:?}",
                fitted.coefficients
            );
        }
        assert!(quality.r_squared > 0.98, "{quality:?}");
        // Uniform +-2% noise has a mean absolute value of 1%.
        assert!(
            (quality.mean_relative_deviation - 0.01).abs() < 0.003,
            "{quality:?}"
        );
    }

    #[test]
    fn data_where_the_gimbal_never_moved_are_refused_by_name() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let samples: Vec<(Features, f64)> = (0..100)
            .map(|_| {
                (
                    Features {
                        gimbal_rate_rad_s: 0.0,
                        ..features(&mut rng)
                    },
                    1.0,
                )
            })
            .collect();
        let err = ErrorModel::fit(ModelForm::Eq15, &samples).unwrap_err();
        assert!(
            matches!(&err, FitError::Degenerate { hint, .. } if hint.contains("w_g")),
            "{err}"
        );
    }

    #[test]
    fn too_few_or_non_finite_samples_are_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut samples: Vec<(Features, f64)> = (0..7).map(|_| (features(&mut rng), 1.0)).collect();
        assert_eq!(
            ErrorModel::fit(ModelForm::Eq15, &samples).unwrap_err(),
            FitError::TooFew(7)
        );
        samples.extend((0..5).map(|_| (features(&mut rng), 1.0)));
        samples[3].1 = f64::NAN;
        assert_eq!(
            ErrorModel::fit(ModelForm::Eq15, &samples).unwrap_err(),
            FitError::NotFinite { index: 3 }
        );
    }

    #[test]
    fn the_estimate_never_falls_below_the_floor() {
        let model = ErrorModel {
            form: ModelForm::Eq15,
            coefficients: [0.0, 0.0, -1.0, 0.1],
            floor_m: 0.05,
        };
        assert_eq!(
            model.estimate(&Features {
                ground_speed_m_s: 5.0,
                los_elevation_rad: 1.0,
                ..Default::default()
            }),
            0.05
        );
    }
}
