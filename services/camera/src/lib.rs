//! The camera service: frames from a V4L2 device, a GStreamer pipeline or a video file go onto
//! `camera/frame`, stamped with their capture time. A missing or failing source is retried,
//! with the service degraded meanwhile, so that unplugging a camera never takes the stack down.

mod freeze;
mod source;

use std::time::Duration;

use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trackdrop_bus::{FramePublisher, Transport};
use trackdrop_messages::{topics, FrameHeader, Header, PixelEncoding, ServiceState};
use trackdrop_runtime::{require, require_positive, Invalid, RunError, ServiceConfig, ServiceNode};

use crate::freeze::FreezeWatch;

pub use source::{CameraError, Capture, Grabbed, Pace, Source};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stamping {
    /// The time the frame reached this process, less `latency_s`.
    #[default]
    Arrival,
    /// The driver's buffer time (V4L2 only), which is the exposure's end.
    Driver,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    pub source: Source,
    pub stamp: Stamping,
    /// From exposure to arrival, for arrival stamps (measure it once: film a clock).
    pub latency_s: f64,
    /// Wait before reopening a source that is missing, failed or frozen.
    pub retry_s: f64,
    /// This many frames in a row identical to the one before mean a frozen camera: the next is
    /// not published and the source is reopened. 0 turns the watch off (for a recording of a
    /// still scene, which can decode to identical frames).
    pub frozen_after_frames: u32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            source: Source::V4l2 {
                device: "/dev/video0".into(),
                width_px: 640,
                height_px: 480,
                fps: 30.0,
            },
            stamp: Stamping::Arrival,
            latency_s: 0.0,
            retry_s: 1.0,
            frozen_after_frames: 10,
        }
    }
}

impl ServiceConfig for CameraConfig {
    fn resolve(&mut self, base: &std::path::Path) {
        if let Source::File { path, .. } = &mut self.source {
            *path = base.join(&*path);
        }
    }

    fn validate(&self) -> Result<(), Invalid> {
        self.source.validate().map_err(|e| e.within("source"))?;
        require_positive(&[("retry_s", self.retry_s)])?;
        require(
            (0.0..1.0).contains(&self.latency_s),
            "latency_s",
            self.latency_s,
            "is outside [0, 1) s",
        )?;
        require(
            self.stamp != Stamping::Driver || matches!(self.source, Source::V4l2 { .. }),
            "stamp",
            self.stamp,
            "needs a V4L2 source",
        )
    }
}

/// A driver time further than this from the arrival time is not on our clock.
const DRIVER_CLOCK_TOLERANCE_NS: u64 = 1_000_000_000;

/// The capture time of a frame that arrived at `arrival_ns`.
fn capture_stamp(config: &CameraConfig, arrival_ns: u64, driver_ns: Option<u64>) -> u64 {
    match (config.stamp, driver_ns) {
        (Stamping::Driver, Some(driver))
            if driver <= arrival_ns && arrival_ns - driver < DRIVER_CLOCK_TOLERANCE_NS =>
        {
            driver
        }
        _ => arrival_ns.saturating_sub((config.latency_s * 1e9) as u64),
    }
}

/// Publishes frames of one geometry; the first frame fixes it (shared memory is sized once).
struct FrameOut<P> {
    publisher: P,
    width_px: u32,
    height_px: u32,
    seq: u64,
}

#[derive(Debug, thiserror::Error)]
#[error("frame is {got_w}x{got_h}, the stream started at {w}x{h}")]
struct SizeChanged {
    got_w: i32,
    got_h: i32,
    w: u32,
    h: u32,
}

pub fn run<T: Transport>(node: &mut ServiceNode<T>, config: &CameraConfig) -> Result<(), RunError> {
    let mut out: Option<FrameOut<T::FramePublisher>> = None;
    let retry = Duration::from_secs_f64(config.retry_s);
    let what = config.source.describe();
    while !node.should_stop() {
        match config.source.open() {
            Ok(capture) => {
                tracing::info!(source = %what, "streaming");
                if stream(node, config, capture, &mut out)? == Streamed::Finished {
                    tracing::info!(source = %what, "end of the video file");
                    return Ok(());
                }
                node.degrade(&"the camera stopped streaming; opening it again")?;
            }
            Err(e) => {
                tracing::warn!(error = %e, retry_s = config.retry_s, "camera unavailable");
                node.degrade(&format_args!("camera unavailable: {e}"))?;
            }
        }
        pause(node, retry)?;
    }
    Ok(())
}

#[derive(Debug, PartialEq, Eq)]
enum Streamed {
    /// The source failed; reopen it.
    Lost,
    /// A file that does not loop ended, or the service was asked to stop.
    Finished,
}

fn stream<T: Transport>(
    node: &mut ServiceNode<T>,
    config: &CameraConfig,
    mut capture: Capture,
    out: &mut Option<FrameOut<T::FramePublisher>>,
) -> Result<Streamed, RunError> {
    let mut next_due_ns = node.now_ns();
    let mut freeze = FreezeWatch::new(config.frozen_after_frames);
    while !node.should_stop() {
        let (image, driver_ns) = match capture.grab() {
            Ok(Grabbed::Frame { image, driver_ns }) => (image, driver_ns),
            Ok(Grabbed::EndOfFile) => return Ok(Streamed::Finished),
            Err(e @ CameraError::Unsupported(_)) => {
                node.counters().reject(&e);
                continue;
            }
            Err(e) => {
                tracing::warn!(error = %e, "camera lost");
                return Ok(Streamed::Lost);
            }
        };
        let stamp_ns = capture_stamp(config, node.now_ns(), driver_ns);
        node.counters().received();
        // `try_clone` in the source made the image continuous, so its bytes are the packed rows.
        let pixels = image
            .data_bytes()
            .map_err(|e| RunError::Failed(e.to_string()))?;
        if freeze.frozen(pixels) {
            node.counters().reject(&format_args!(
                "frozen: {} frames in a row the same as the one before; reopening",
                config.frozen_after_frames
            ));
            return Ok(Streamed::Lost);
        }
        publish(node, out, &image, pixels, stamp_ns)?;
        node.set_state(ServiceState::Running)?;
        node.keep_alive()?;
        if let Some(period_s) = capture.file_period_s() {
            next_due_ns += (period_s * 1e9) as u64;
            let now = node.now_ns();
            // A decoder that fell behind does not try to catch up in a burst.
            next_due_ns = next_due_ns.max(now);
            pause(node, Duration::from_nanos(next_due_ns - now))?;
        }
    }
    Ok(Streamed::Finished)
}

fn publish<T: Transport>(
    node: &mut ServiceNode<T>,
    out: &mut Option<FrameOut<T::FramePublisher>>,
    image: &opencv::core::Mat,
    bytes: &[u8],
    stamp_ns: u64,
) -> Result<(), RunError> {
    let (w, h) = (image.cols(), image.rows());
    if out.is_none() {
        let (width_px, height_px) = (w as u32, h as u32);
        let len = (width_px * height_px * PixelEncoding::Bgr8.bytes_per_pixel()) as usize;
        let publisher = node.bus().frame_publisher(topics::CAMERA_FRAME, len)?;
        tracing::info!(width_px, height_px, "first frame");
        *out = Some(FrameOut {
            publisher,
            width_px,
            height_px,
            seq: 0,
        });
    }
    let out = out.as_mut().expect("opened above");
    if (w as u32, h as u32) != (out.width_px, out.height_px) {
        node.counters().reject(&SizeChanged {
            got_w: w,
            got_h: h,
            w: out.width_px,
            h: out.height_px,
        });
        return Ok(());
    }
    let header = FrameHeader::packed(
        Header {
            stamp_ns,
            seq: out.seq,
            source: node.name(),
        },
        out.width_px,
        out.height_px,
        PixelEncoding::Bgr8,
    );
    let header = FrameHeader {
        published_ns: node.now_ns(),
        ..header
    };
    out.publisher
        .publish_with(header, |_, buffer| buffer.copy_from_slice(bytes))?;
    out.seq += 1;
    node.counters().published();
    Ok(())
}

/// Waits, heartbeats included, or until asked to stop.
fn pause<T: Transport>(node: &ServiceNode<T>, duration: Duration) -> Result<(), RunError> {
    let until = node.now_ns() + duration.as_nanos() as u64;
    loop {
        node.keep_alive()?;
        let now = node.now_ns();
        if now >= until || node.should_stop() {
            return Ok(());
        }
        node.wait(&[], Duration::from_nanos(until - now))?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capture_time_is_the_drivers_when_it_is_on_our_clock() {
        let driver = CameraConfig {
            stamp: Stamping::Driver,
            latency_s: 0.02,
            ..Default::default()
        };
        let arrival = 5_000_000_000;
        assert_eq!(
            capture_stamp(&driver, arrival, Some(4_990_000_000)),
            4_990_000_000
        );
        // A driver on another clock (or none) falls back to arrival less the latency.
        assert_eq!(capture_stamp(&driver, arrival, Some(900)), 4_980_000_000);
        assert_eq!(
            capture_stamp(&driver, arrival, Some(arrival + 1)),
            4_980_000_000
        );
        assert_eq!(capture_stamp(&driver, arrival, None), 4_980_000_000);
    }

    #[test]
    fn a_config_names_what_is_wrong() {
        let mut config = CameraConfig {
            stamp: Stamping::Driver,
            source: Source::Gstreamer {
                pipeline: "v4l2src ! appsink".into(),
            },
            ..Default::default()
        };
        assert!(config.validate().unwrap_err().to_string().contains("V4L2"));
        config.stamp = Stamping::Arrival;
        config.retry_s = 0.0;
        assert!(config
            .validate()
            .unwrap_err()
            .to_string()
            .contains("retry_s"));
        let parsed: CameraConfig = toml::from_str(
            "source = { kind = \"file\", path = \"/nonexistent.mp4\", loop = false, pace = \"max\" }",
        )
        .unwrap();
        assert!(parsed
            .validate()
            .unwrap_err()
            .to_string()
            .contains("does not exist"));
    }
}
