//! The fusion service's config: which filter, the tracker's rules and how often the tracks go
//! out.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use trackdrop_config::{require_rate, Invalid, ServiceConfig};

use crate::dac_cv::DacCvConfig;
use crate::dac_imm::DacImmConfig;
use crate::error_model::{ErrorModel, ModelFileError};
use crate::filter::AdaptiveNoise;
use crate::tracker::TrackerConfig;
use crate::FilterSpec;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    pub filter: FilterSpec,
    /// A model from `trackdrop fit-error-model` (or `eval fusion --model-out`): the error
    /// model of a filter that takes one (DAC-KF, DAC-CV, DAC-IMM); any other filter becomes
    /// DAC-KF with it.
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
    fn validate(&self) -> Result<(), Invalid> {
        require_rate("publish_rate_hz", self.publish_rate_hz, 1000.0)?;
        self.filter.validate().map_err(|e| e.within("filter"))?;
        self.tracker.validate().map_err(|e| e.within("tracker"))
    }

    fn resolve(&mut self, base: &Path) {
        self.error_model_file = self.error_model_file.as_ref().map(|f| base.join(f));
    }
}

impl FusionConfig {
    /// The filter to run, with the model file's fit when the config names one (the file's
    /// text got from `read`).
    pub fn spec(
        &self,
        read: impl FnOnce(&Path) -> std::io::Result<String>,
    ) -> Result<FilterSpec, ModelFileError> {
        let Some(path) = &self.error_model_file else {
            return Ok(self.filter);
        };
        let model = ErrorModel::from_file(path, read)?;
        Ok(match self.filter {
            FilterSpec::DacKf { adaptation, .. } => FilterSpec::DacKf { model, adaptation },
            FilterSpec::DacCv(c) => FilterSpec::DacCv(DacCvConfig { model, ..c }),
            FilterSpec::DacImm(c) => FilterSpec::DacImm(DacImmConfig { model, ..c }),
            _ => FilterSpec::DacKf {
                model,
                adaptation: AdaptiveNoise::default(),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_model_file(filter: FilterSpec) -> FilterSpec {
        let fitted = ErrorModel::constant(0.7);
        let config = FusionConfig {
            filter,
            error_model_file: Some(PathBuf::from("model.json")),
            ..Default::default()
        };
        config
            .spec(|_| Ok(serde_json::to_string(&fitted).unwrap()))
            .unwrap()
    }

    #[test]
    fn a_model_file_is_the_model_of_a_filter_that_takes_one_and_makes_any_other_dac_kf() {
        let tuned = DacCvConfig {
            measurement_scale: 3.0,
            ..Default::default()
        };
        let FilterSpec::DacCv(c) = with_model_file(FilterSpec::DacCv(tuned)) else {
            panic!("not DAC-CV");
        };
        assert_eq!(c.model, ErrorModel::constant(0.7));
        assert_eq!(c.measurement_scale, 3.0);
        let FilterSpec::DacImm(c) = with_model_file(FilterSpec::DacImm(DacImmConfig::default()))
        else {
            panic!("not DAC-IMM");
        };
        assert_eq!(c.model, ErrorModel::constant(0.7));
        assert!(matches!(
            with_model_file(FusionConfig::default().filter),
            FilterSpec::DacKf { model, .. } if model == ErrorModel::constant(0.7)
        ));
    }
}
