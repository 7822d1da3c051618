//! Where frames come from: OpenCV's VideoCapture opened on a V4L2 device, a GStreamer pipeline
//! or a video file, and the one thing each reports differently, the time of a frame.

use std::path::PathBuf;

use opencv::core::Mat;
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use serde::{Deserialize, Serialize};
use trackdrop_runtime::{require, Invalid};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Source {
    /// A V4L2 device (`/dev/video0`). Width, height and rate are requested, 0 = the driver's.
    V4l2 {
        device: PathBuf,
        #[serde(default)]
        width_px: u32,
        #[serde(default)]
        height_px: u32,
        #[serde(default)]
        fps: f64,
    },
    /// A GStreamer pipeline ending in `appsink` (the Jetson's `nvarguscamerasrc ! ...`).
    Gstreamer { pipeline: String },
    /// A recorded video, played at its own frame rate (or as fast as it decodes).
    File {
        path: PathBuf,
        #[serde(default = "yes", rename = "loop")]
        repeat: bool,
        #[serde(default)]
        pace: Pace,
    },
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pace {
    /// One frame per 1/fps of the file, as the camera delivered them.
    #[default]
    Recorded,
    /// As fast as the file decodes (replays, benchmarks).
    Max,
}

#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("cannot open {0}")]
    NotOpened(String),
    #[error("{0} delivered no frame (unplugged or stalled)")]
    NoFrame(String),
    #[error("frame of OpenCV type {0} is neither 8-bit grey nor 8-bit BGR")]
    Unsupported(i32),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// The next frame, or the end of a file that does not loop.
pub enum Grabbed {
    /// A packed BGR8 image and, for V4L2, the driver's buffer time (CLOCK_MONOTONIC, ns).
    Frame {
        image: Mat,
        driver_ns: Option<u64>,
    },
    EndOfFile,
}

/// An opened source.
pub struct Capture {
    capture: VideoCapture,
    source: Source,
    /// A file's frame period; None for live sources, which pace themselves.
    file_period_s: Option<f64>,
    raw: Mat,
}

impl Source {
    pub fn describe(&self) -> String {
        match self {
            Source::V4l2 { device, .. } => format!("V4L2 device {}", device.display()),
            Source::Gstreamer { pipeline } => format!("GStreamer pipeline `{pipeline}`"),
            Source::File { path, .. } => format!("video file {}", path.display()),
        }
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        match self {
            Source::V4l2 { fps, .. } => require(
                fps.is_finite() && *fps >= 0.0,
                "fps",
                fps,
                "must be 0 (the driver's) or positive",
            ),
            Source::Gstreamer { pipeline } => require(
                pipeline.contains("appsink"),
                "pipeline",
                pipeline,
                "must end in appsink for OpenCV to read it",
            ),
            Source::File { path, .. } => require(path.is_file(), "path", path, "does not exist"),
        }
    }

    pub fn open(&self) -> Result<Capture, CameraError> {
        let not_opened = || CameraError::NotOpened(self.describe());
        let capture = match self {
            Source::V4l2 {
                device,
                width_px,
                height_px,
                fps,
            } => {
                // A missing device is checked here: OpenCV would only log a warning.
                if !device.exists() {
                    return Err(not_opened());
                }
                let mut capture =
                    VideoCapture::from_file(device.to_string_lossy().as_ref(), videoio::CAP_V4L2)?;
                for (property, value) in [
                    (videoio::CAP_PROP_FRAME_WIDTH, f64::from(*width_px)),
                    (videoio::CAP_PROP_FRAME_HEIGHT, f64::from(*height_px)),
                    (videoio::CAP_PROP_FPS, *fps),
                ] {
                    if value > 0.0 {
                        capture.set(property, value)?;
                    }
                }
                capture
            }
            Source::Gstreamer { pipeline } => {
                VideoCapture::from_file(pipeline, videoio::CAP_GSTREAMER)?
            }
            Source::File { path, .. } => {
                VideoCapture::from_file(path.to_string_lossy().as_ref(), videoio::CAP_ANY)?
            }
        };
        if !capture.is_opened()? {
            return Err(not_opened());
        }
        let file_period_s = match self {
            Source::File {
                pace: Pace::Recorded,
                ..
            } => {
                let fps = capture.get(videoio::CAP_PROP_FPS)?;
                // Some containers carry no rate; 30 Hz is the common camera's.
                Some(
                    1.0 / if fps.is_finite() && fps > 0.0 {
                        fps
                    } else {
                        30.0
                    },
                )
            }
            _ => None,
        };
        Ok(Capture {
            capture,
            source: self.clone(),
            file_period_s,
            raw: Mat::default(),
        })
    }
}

impl Capture {
    /// Seconds between frames of a paced file; live sources block in `grab` instead.
    pub fn file_period_s(&self) -> Option<f64> {
        self.file_period_s
    }

    pub fn grab(&mut self) -> Result<Grabbed, CameraError> {
        if !self.capture.read(&mut self.raw)? || self.raw.empty() {
            return match self.source {
                Source::File { repeat: true, .. } => {
                    self.capture.set(videoio::CAP_PROP_POS_FRAMES, 0.0)?;
                    if self.capture.read(&mut self.raw)? && !self.raw.empty() {
                        self.frame()
                    } else {
                        Err(CameraError::NoFrame(self.source.describe()))
                    }
                }
                Source::File { repeat: false, .. } => Ok(Grabbed::EndOfFile),
                _ => Err(CameraError::NoFrame(self.source.describe())),
            };
        }
        self.frame()
    }

    fn frame(&mut self) -> Result<Grabbed, CameraError> {
        let image = match self.raw.typ() {
            opencv::core::CV_8UC3 => self.raw.try_clone()?,
            opencv::core::CV_8UC1 => {
                let mut bgr = Mat::default();
                imgproc::cvt_color_def(&self.raw, &mut bgr, imgproc::COLOR_GRAY2BGR)?;
                bgr
            }
            other => return Err(CameraError::Unsupported(other)),
        };
        // V4L2 reports the kernel's buffer time, on CLOCK_MONOTONIC, in milliseconds.
        let driver_ns = match self.source {
            Source::V4l2 { .. } => {
                let ms = self.capture.get(videoio::CAP_PROP_POS_MSEC)?;
                (ms.is_finite() && ms > 0.0).then_some((ms * 1e6) as u64)
            }
            _ => None,
        };
        Ok(Grabbed::Frame { image, driver_ns })
    }
}

#[cfg(test)]
mod tests {
    use opencv::core::{Scalar, Size, CV_8UC3};
    use opencv::videoio::VideoWriter;

    use super::*;

    /// A short MJPEG file whose frame i is filled with grey level 10 * i.
    pub(crate) fn write_video(path: &std::path::Path, frames: u8, fps: f64) {
        let fourcc = VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
        let mut writer =
            VideoWriter::new(path.to_str().unwrap(), fourcc, fps, Size::new(64, 48), true).unwrap();
        assert!(writer.is_opened().unwrap(), "cannot write {path:?}");
        for i in 0..frames {
            let level = f64::from(i) * 10.0;
            let image =
                Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(level)).unwrap();
            writer.write(&image).unwrap();
        }
    }

    fn level(grabbed: Grabbed) -> u8 {
        match grabbed {
            Grabbed::Frame { image, driver_ns } => {
                assert_eq!((image.cols(), image.rows(), driver_ns), (64, 48, None));
                image.at_2d::<opencv::core::Vec3b>(24, 32).unwrap()[0]
            }
            Grabbed::EndOfFile => panic!("early end of file"),
        }
    }

    #[test]
    fn a_file_plays_in_order_at_its_rate_and_loops_or_ends() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.avi");
        write_video(&path, 4, 25.0);
        let once = Source::File {
            path: path.clone(),
            repeat: false,
            pace: Pace::Recorded,
        };
        let mut capture = once.open().unwrap();
        assert!((capture.file_period_s().unwrap() - 0.04).abs() < 1e-9);
        let levels: Vec<u8> = (0..4).map(|_| level(capture.grab().unwrap())).collect();
        // MJPEG is lossy, by a grey level or two.
        for (i, l) in levels.iter().enumerate() {
            assert!((i32::from(*l) - 10 * i as i32).abs() <= 2, "{levels:?}");
        }
        assert!(matches!(capture.grab().unwrap(), Grabbed::EndOfFile));

        let looping = Source::File {
            path,
            repeat: true,
            pace: Pace::Max,
        };
        let mut capture = looping.open().unwrap();
        assert_eq!(capture.file_period_s(), None);
        let levels: Vec<u8> = (0..6).map(|_| level(capture.grab().unwrap())).collect();
        assert!(levels[4] <= 2 && levels[5].abs_diff(10) <= 2, "{levels:?}");
    }

    #[test]
    fn a_missing_device_or_file_and_a_pipeline_without_appsink_are_named() {
        let device = Source::V4l2 {
            device: "/dev/video-not-there".into(),
            width_px: 0,
            height_px: 0,
            fps: 0.0,
        };
        let error = device.open().err().expect("no such device");
        assert_eq!(
            error.to_string(),
            "cannot open V4L2 device /dev/video-not-there"
        );
        let file = Source::File {
            path: "/nonexistent/clip.avi".into(),
            repeat: true,
            pace: Pace::Recorded,
        };
        assert!(file
            .validate()
            .unwrap_err()
            .to_string()
            .contains("does not exist"));
        let pipeline = Source::Gstreamer {
            pipeline: "videotestsrc ! autovideosink".into(),
        };
        assert!(pipeline
            .validate()
            .unwrap_err()
            .to_string()
            .contains("appsink"));
    }
}
