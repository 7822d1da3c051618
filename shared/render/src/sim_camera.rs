//! The simulator's camera as a whole: a [`Renderer`] set up from a scenario's camera spec (an
//! ideal pinhole or a calibration file), the exposure schedule, and the scene at each
//! exposure: the target's footprint at its heading and the distractors.

use std::sync::Arc;

use opencv::core::{Mat, Rect};
use trackdrop_geometry::{calibration, CameraModel, Pose};
use trackdrop_sim::scenario::Scenario;
use trackdrop_sim::scene::Scene;

use crate::{GroundTexture, Patch, RenderError, RenderSettings, Renderer};

#[derive(Debug, thiserror::Error)]
pub enum SimCameraError {
    #[error("camera calibration: {0}")]
    Calibration(#[from] trackdrop_geometry::calibration::CalibrationError),
    #[error("camera: {0}")]
    Camera(#[from] trackdrop_geometry::CameraError),
    #[error(transparent)]
    Render(#[from] RenderError),
}

pub struct SimCamera {
    renderer: Renderer,
    period_s: f64,
    next_exposure_s: f64,
    frame_index: u64,
}

impl SimCamera {
    /// The camera of `scenario`, over the ground its seed generates.
    pub fn new(scenario: &Scenario) -> Result<Self, SimCameraError> {
        Self::with_ground(scenario, Self::ground_of(scenario)?)
    }

    /// The ground texture `new` would render `scenario` over, to share between cameras.
    pub fn ground_of(scenario: &Scenario) -> Result<Arc<GroundTexture>, SimCameraError> {
        let texture = GroundTexture::generate(scenario.seed).map_err(RenderError::from)?;
        Ok(Arc::new(texture))
    }

    /// The camera of `scenario` over `ground`, its noise still from the scenario's seed.
    pub fn with_ground(
        scenario: &Scenario,
        ground: Arc<GroundTexture>,
    ) -> Result<Self, SimCameraError> {
        let spec = &scenario.camera;
        let size = (spec.width_px, spec.height_px);
        let camera = match &spec.calibration {
            // The world reads its own files, as it reads the scenario that names this one.
            Some(path) => calibration::from_file(path, Some(size), trackdrop_config::read_text)?,
            None => CameraModel::ideal(spec.focal_px, size.0, size.1)?,
        };
        let renderer = Renderer::with_ground(
            camera,
            scenario.world.mount,
            scenario.world.ground_down_m,
            RenderSettings {
                exposure_s: spec.exposure_s,
                noise_sigma: spec.noise_sigma,
                seed: scenario.seed,
            },
            ground,
        )?;
        Ok(Self {
            renderer,
            period_s: 1.0 / spec.rate_hz,
            next_exposure_s: 0.0,
            frame_index: 0,
        })
    }

    pub fn camera(&self) -> &CameraModel {
        self.renderer.camera()
    }

    pub fn size(&self) -> (u32, u32) {
        let c = self.renderer.camera();
        (c.width_px, c.height_px)
    }

    /// The index of the exposure due at `t_s`, if one is.
    pub fn exposure_due(&mut self, t_s: f64) -> Option<u64> {
        if t_s + 1e-9 < self.next_exposure_s {
            return None;
        }
        self.next_exposure_s += self.period_s;
        self.frame_index += 1;
        Some(self.frame_index - 1)
    }

    /// The scene as the camera sees it now from the platform at `pose` (the simulator's own
    /// vehicle, or an external autopilot's).
    pub fn render(
        &mut self,
        scene: &Scene,
        pose: &Pose,
        frame_index: u64,
    ) -> Result<Mat, RenderError> {
        Ok(self
            .renderer
            .render(pose, &patches(scene), frame_index)?
            .clone())
    }

    /// Only the parts of that frame around the target and the distractors, each with its
    /// place in the frame (`Renderer::render_regions`).
    pub fn render_regions(
        &mut self,
        scene: &Scene,
        pose: &Pose,
        frame_index: u64,
        margin_px: i32,
    ) -> Result<Vec<(Rect, Mat)>, RenderError> {
        self.renderer
            .render_regions(pose, &patches(scene), frame_index, margin_px)
    }
}

/// The target's footprint at its heading and the distractors', as the camera draws them.
fn patches(scene: &Scene) -> Vec<Patch> {
    let t = scene.time_s();
    let target = scene.target();
    let (centre, _) = target.motion.at(t);
    let mut patches = vec![Patch {
        corners_ned_m: target
            .appearance
            .corners_ned_m(&centre, target.motion.heading_at(t)),
        colour_bgr: target.appearance.colour_bgr,
    }];
    patches.extend(scene.distractors().iter().map(|d| Patch {
        corners_ned_m: d.appearance.corners_ned_m(&d.at_ned_m, d.heading_rad),
        colour_bgr: d.appearance.colour_bgr,
    }));
    // Distractors first, so the target is drawn over one it crosses.
    patches.rotate_left(1);
    patches
}
