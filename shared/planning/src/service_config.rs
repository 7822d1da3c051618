//! The planner service's config file: the planner's own keys (`PlannerConfig`), its rate and
//! the operators it takes authorizations from. Here rather than in the service, so that what
//! reads the file elsewhere (the recorder, drawing the geofence) reads it as the planner does.

use serde::{Deserialize, Serialize};
use trackdrop_authorization::OperatorKey;
use trackdrop_config::{require, Invalid, ServiceConfig};

use crate::decision::PlannerConfig;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerServiceConfig {
    pub rate_hz: f64,
    /// The operators whose signed authorizations count; none: nothing is ever released.
    pub operators: Vec<OperatorKey>,
    #[serde(flatten)]
    pub planner: PlannerConfig,
}

impl Default for PlannerServiceConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            operators: Vec::new(),
            planner: PlannerConfig::default(),
        }
    }
}

impl ServiceConfig for PlannerServiceConfig {
    fn validate(&self) -> Result<(), Invalid> {
        let rate = self.rate_hz;
        require(
            (5.0..=200.0).contains(&rate),
            "rate_hz",
            rate,
            "is outside [5, 200]",
        )?;
        self.planner.validate()
    }
}
