//! The simulated camera on the frame topic: which exposures are taken (a scenario may drop
//! some), each rendered from a pose over the scene, and published after the camera's latency
//! and jitter, stamped with its exposure. Both the whole simulator and the world that follows
//! an external autopilot use it, so that a frame is the same frame either way.

use std::collections::VecDeque;

use opencv::core::Mat;
use opencv::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use trackdrop_bus::{FramePublisher, Transport};
use trackdrop_geometry::Pose;
use trackdrop_messages::{topics, FrameHeader, Header, PixelEncoding};
use trackdrop_render::SimCamera;
use trackdrop_runtime::{RunError, ServiceNode};
use trackdrop_sim::scenario::{CameraSpec, Scenario};
use trackdrop_sim::scene::Scene;

pub struct CameraOut<T: Transport> {
    camera: SimCamera,
    spec: CameraSpec,
    publisher: T::FramePublisher,
    rng: ChaCha8Rng,
    /// Rendered frames by publication time: (publish at, exposure, image), in scene seconds.
    pending: VecDeque<(f64, f64, Mat)>,
    size: (u32, u32),
    sent: u64,
}

/// An exposure to render: its index and its instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    pub index: u64,
    pub t_s: f64,
}

impl<T: Transport> CameraOut<T> {
    pub fn new(node: &ServiceNode<T>, scenario: &Scenario) -> Result<Self, RunError> {
        let camera = SimCamera::new(scenario).map_err(|e| RunError::Failed(e.to_string()))?;
        let size = camera.size();
        let publisher = node.bus().frame_publisher(
            topics::CAMERA_FRAME,
            (size.0 * size.1 * PixelEncoding::Bgr8.bytes_per_pixel()) as usize,
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        rng.set_stream(3);
        Ok(Self {
            camera,
            spec: scenario.camera.clone(),
            publisher,
            rng,
            pending: VecDeque::new(),
            size,
            sent: 0,
        })
    }

    /// The exposure due at `t_s`, unless the scenario drops it.
    pub fn exposure_due(&mut self, t_s: f64) -> Option<Exposure> {
        let index = self.camera.exposure_due(t_s)?;
        let dropped = self.spec.loses_frame(&mut self.rng);
        (!dropped).then_some(Exposure { index, t_s })
    }

    /// Renders `exposure` over `scene` (at the exposure's instant) from `pose`, and schedules
    /// it for publication.
    pub fn take(&mut self, exposure: Exposure, scene: &Scene, pose: &Pose) -> Result<(), RunError> {
        let image = self
            .camera
            .render(scene, pose, exposure.index)
            .map_err(|e| RunError::Failed(format!("rendering failed: {e}")))?;
        let publish_at =
            exposure.t_s + self.spec.latency_s + self.spec.jitter_draw_s(&mut self.rng);
        self.pending.push_back((publish_at, exposure.t_s, image));
        Ok(())
    }

    /// Publishes every frame due by `t_s`; `stamp` puts scene seconds on the bus clock.
    pub fn publish_due(
        &mut self,
        t_s: f64,
        node: &ServiceNode<T>,
        stamp: impl Fn(f64) -> u64,
    ) -> Result<(), RunError> {
        let (width, height) = self.size;
        while self.pending.front().is_some_and(|(at, _, _)| *at <= t_s) {
            let (_, exposure_s, image) = self.pending.pop_front().expect("checked above");
            let header = FrameHeader {
                published_ns: node.now_ns(),
                ..FrameHeader::packed(
                    Header {
                        stamp_ns: stamp(exposure_s),
                        seq: self.sent,
                        source: node.name(),
                    },
                    width,
                    height,
                    PixelEncoding::Bgr8,
                )
            };
            let bytes = image
                .data_bytes()
                .map_err(|e| RunError::Failed(e.to_string()))?;
            self.publisher
                .publish_with(header, |_, buffer| buffer.copy_from_slice(bytes))?;
            self.sent += 1;
            node.counters().published();
        }
        Ok(())
    }

    pub fn sent(&self) -> u64 {
        self.sent
    }
}
