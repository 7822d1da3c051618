//! The fusion service's config: which filter, the tracker's rules and how often the tracks go
//! out.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use trackdrop_config::{require_rate, Invalid, ServiceConfig};

use crate::error_model::{ErrorModel, ModelFileError};
use crate::filter::AdaptiveNoise;
use crate::tracker::TrackerConfig;
use crate::FilterSpec;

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
    /// The filter to run: DAC-KF with the model file's fit when the config names one, the
    /// file's text got from `read`.
    pub fn spec(
        &self,
        read: impl FnOnce(&Path) -> std::io::Result<String>,
    ) -> Result<FilterSpec, ModelFileError> {
        match &self.error_model_file {
            Some(path) => Ok(FilterSpec::DacKf {
                model: ErrorModel::from_file(path, read)?,
                adaptation: AdaptiveNoise::default(),
            }),
            None => Ok(self.filter),
        }
    }
}
