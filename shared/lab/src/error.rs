use std::path::PathBuf;

/// Why an evaluation could not produce its report.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    #[error(transparent)]
    Fall(#[from] trackdrop_ballistics::fall::FallError),
    #[error("the RK4 fall from {height_m} m did not reach the ground")]
    Rk4 { height_m: f64 },
    #[error(transparent)]
    Release(#[from] trackdrop_ballistics::release::ReleaseError),
    #[error(transparent)]
    Dispersion(#[from] trackdrop_ballistics::dispersion::DispersionError),
    #[error(transparent)]
    Camera(#[from] trackdrop_render::SimCameraError),
    #[error(transparent)]
    Render(#[from] trackdrop_render::RenderError),
    #[error(transparent)]
    Detect(#[from] trackdrop_perception::DetectError),
    #[error(transparent)]
    Locate(#[from] trackdrop_geolocation::LocateError),
    #[error(transparent)]
    Authorization(#[from] trackdrop_authorization::AuthError),
    #[error(transparent)]
    Fit(#[from] trackdrop_fusion::error_model::FitError),
    #[error("an observation of frame {0}, which was never exposed")]
    UnexposedFrame(u64),
    #[error("the rendered evaluation needs {path}: {source}")]
    RenderedScenario {
        path: PathBuf,
        #[source]
        source: Box<trackdrop_sim::scenario::ScenarioError>,
    },
    #[error("the {service}'s config: {source}")]
    Config {
        service: &'static str,
        #[source]
        source: trackdrop_config::ConfigError,
    },
    #[error("the fusion's error model: {0}")]
    ErrorModel(#[from] trackdrop_fusion::error_model::ModelFileError),
    #[error("an evaluation needs at least one run")]
    NoRuns,
    #[error("run {run}: {source}")]
    Run {
        run: u64,
        #[source]
        source: Box<LabError>,
    },
    #[error("cannot create {path}: {source}")]
    Folder {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot draw {path}: {message}")]
    Plot { path: PathBuf, message: String },
}
