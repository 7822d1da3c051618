//! YOLO through OpenCV DNN: the frame is letterboxed into the network's square input, the
//! output decoded in YOLOv5 (`[N, 5 + C]`, objectness times class score) or YOLOv8
//! (`[4 + C, N]`, class scores only) layout, filtered by class and score, and thinned by
//! per-class non-maximum suppression. The decode and NMS are plain functions on slices, so
//! they are tested on crafted tensors without a model.

use std::path::{Path, PathBuf};

use opencv::core::{self, Mat, Scalar, Size, ToInputArray, CV_32F, CV_8UC3};
use opencv::dnn;
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trackdrop_config::{require, Invalid};

use crate::{Blob, DetectError};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// From the output's shape: the attribute axis is the shorter one.
    #[default]
    Auto,
    V5,
    V8,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct YoloConfig {
    /// The ONNX file (an Ultralytics export: `yolo export format=onnx`).
    pub model: PathBuf,
    /// Side of the network's square input, in pixels.
    pub input_px: u32,
    pub layout: Layout,
    /// Class ids kept; empty keeps every class.
    pub classes: Vec<u32>,
    pub score_threshold: f32,
    /// Boxes of one class overlapping a better one by more than this IoU are dropped.
    pub nms_iou: f32,
    pub max_detections: usize,
}

impl Default for YoloConfig {
    fn default() -> Self {
        Self {
            model: PathBuf::new(),
            input_px: 640,
            layout: Layout::Auto,
            classes: Vec::new(),
            score_threshold: 0.25,
            nms_iou: 0.45,
            max_detections: 16,
        }
    }
}

impl YoloConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        let model = &self.model;
        require(!model.as_os_str().is_empty(), "model", model, "is not set")?;
        require(model.is_file(), "model", model, "does not exist")?;
        require(
            (32..=4096).contains(&self.input_px) && self.input_px % 32 == 0,
            "input_px",
            self.input_px,
            "is not a multiple of 32 in 32..4096",
        )?;
        for (key, v) in [
            ("score_threshold", self.score_threshold),
            ("nms_iou", self.nms_iou),
        ] {
            require((0.0..=1.0).contains(&v), key, v, "is outside 0..1")?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum YoloError {
    #[error("YOLO model {0} does not exist")]
    Missing(PathBuf),
    #[error("YOLO model {path} cannot be read: {reason}")]
    Malformed { path: PathBuf, reason: String },
    #[error("output of shape {0:?} is neither YOLOv5's [1, N, 5 + C] nor YOLOv8's [1, 4 + C, N]")]
    Shape(Vec<i32>),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// How a frame maps into the network input: scaled by `scale`, then padded by `pad_px`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub scale: f64,
    pub pad_px: [i32; 2],
    pub scaled_px: [i32; 2],
    pub input_px: i32,
}

impl Letterbox {
    pub fn fit(width_px: i32, height_px: i32, input_px: u32) -> Self {
        let input = input_px as i32;
        let scale =
            (f64::from(input) / f64::from(width_px)).min(f64::from(input) / f64::from(height_px));
        let scaled = |side: i32| ((f64::from(side) * scale).round() as i32).clamp(1, input);
        let scaled_px = [scaled(width_px), scaled(height_px)];
        Self {
            scale,
            pad_px: [(input - scaled_px[0]) / 2, (input - scaled_px[1]) / 2],
            scaled_px,
            input_px: input,
        }
    }

    /// A point of the network input (pixel edges at integers, as YOLO's boxes are) in the
    /// frame's pixels (trackdrop's: pixel centres at integers).
    pub fn to_frame(&self, input: [f32; 2]) -> [f32; 2] {
        let back = |v: f32, pad: i32| ((f64::from(v) - f64::from(pad)) / self.scale - 0.5) as f32;
        [
            back(input[0], self.pad_px[0]),
            back(input[1], self.pad_px[1]),
        ]
    }

    fn apply(&self, bgr: &impl ToInputArray) -> Result<Mat, opencv::Error> {
        let mut scaled = Mat::default();
        imgproc::resize(
            bgr,
            &mut scaled,
            Size::new(self.scaled_px[0], self.scaled_px[1]),
            0.0,
            0.0,
            imgproc::INTER_LINEAR,
        )?;
        let [left, top] = self.pad_px;
        let mut boxed = Mat::default();
        // Ultralytics pads with grey 114, which its models were trained on.
        core::copy_make_border(
            &scaled,
            &mut boxed,
            top,
            self.input_px - self.scaled_px[1] - top,
            left,
            self.input_px - self.scaled_px[0] - left,
            core::BORDER_CONSTANT,
            Scalar::all(114.0),
        )?;
        Ok(boxed)
    }
}

/// A decoded box in network input pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub centre_px: [f32; 2],
    pub size_px: [f32; 2],
    pub score: f32,
    pub class_id: u32,
}

impl Candidate {
    fn iou(&self, other: &Candidate) -> f32 {
        let span = |a: &Candidate, i: usize| {
            (
                a.centre_px[i] - a.size_px[i] / 2.0,
                a.centre_px[i] + a.size_px[i] / 2.0,
            )
        };
        let overlap = |i: usize| {
            let ((a0, a1), (b0, b1)) = (span(self, i), span(other, i));
            (a1.min(b1) - a0.max(b0)).max(0.0)
        };
        let inter = overlap(0) * overlap(1);
        let union = self.size_px[0] * self.size_px[1] + other.size_px[0] * other.size_px[1] - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// The boxes of one output tensor (`dims` without the batch axis), best class per anchor,
/// those of a kept class above `config.score_threshold`. Non-finite values are skipped.
pub fn decode(
    output: &[f32],
    dims: [usize; 2],
    config: &YoloConfig,
) -> Result<Vec<Candidate>, YoloError> {
    let shape_error = || YoloError::Shape(vec![1, dims[0] as i32, dims[1] as i32]);
    if output.len() != dims[0] * dims[1] {
        return Err(shape_error());
    }
    let layout = match config.layout {
        Layout::Auto if dims[0] < dims[1] => Layout::V8,
        Layout::Auto => Layout::V5,
        chosen => chosen,
    };
    // (anchors, attributes, the value of attribute r of anchor a)
    let (anchors, attributes, first_class) = match layout {
        Layout::V8 => (dims[1], dims[0], 4),
        _ => (dims[0], dims[1], 5),
    };
    if attributes <= first_class {
        return Err(shape_error());
    }
    let at = |a: usize, r: usize| match layout {
        Layout::V8 => output[r * anchors + a],
        _ => output[a * attributes + r],
    };
    let kept = |class: u32| config.classes.is_empty() || config.classes.contains(&class);
    let mut found = Vec::new();
    for a in 0..anchors {
        let objectness = if layout == Layout::V8 { 1.0 } else { at(a, 4) };
        let best = (first_class..attributes)
            .map(|r| ((r - first_class) as u32, objectness * at(a, r)))
            .filter(|(class, score)| kept(*class) && score.is_finite())
            .max_by(|x, y| x.1.total_cmp(&y.1));
        let Some((class_id, score)) = best else {
            continue;
        };
        let b = [at(a, 0), at(a, 1), at(a, 2), at(a, 3)];
        if score < config.score_threshold
            || !b.iter().all(|v| v.is_finite())
            || b[2] <= 0.0
            || b[3] <= 0.0
        {
            continue;
        }
        found.push(Candidate {
            centre_px: [b[0], b[1]],
            size_px: [b[2], b[3]],
            score,
            class_id,
        });
    }
    Ok(found)
}

/// Greedy per-class non-maximum suppression, best first, at most `max` boxes.
pub fn suppress(mut candidates: Vec<Candidate>, iou: f32, max: usize) -> Vec<Candidate> {
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Candidate> = Vec::new();
    for c in candidates {
        if kept.len() == max {
            break;
        }
        if kept
            .iter()
            .all(|k| k.class_id != c.class_id || k.iou(&c) <= iou)
        {
            kept.push(c);
        }
    }
    kept
}

pub struct YoloDetector {
    net: dnn::Net,
    config: YoloConfig,
}

impl YoloDetector {
    /// Loads the model and runs it once on a blank input, so that a wrong or broken file is
    /// an error now rather than at the first frame.
    pub fn load(config: &YoloConfig) -> Result<Self, YoloError> {
        let path = config.model.as_path();
        if !path.is_file() {
            return Err(YoloError::Missing(path.to_owned()));
        }
        let malformed = |e: opencv::Error| YoloError::Malformed {
            path: path.to_owned(),
            reason: e.message,
        };
        let net = dnn::read_net_from_onnx(path.as_os_str()).map_err(malformed)?;
        let mut detector = Self {
            net,
            config: config.clone(),
        };
        let side = config.input_px as i32;
        let blank = Mat::new_rows_cols_with_default(side, side, CV_8UC3, Scalar::all(114.0))?;
        detector.run(&blank).map_err(|e| match e {
            YoloError::OpenCv(e) => malformed(e),
            other => other,
        })?;
        Ok(detector)
    }

    pub fn model(&self) -> &Path {
        &self.config.model
    }

    fn run(
        &mut self,
        bgr: &(impl MatTraitConst + ToInputArray),
    ) -> Result<(Letterbox, Vec<Candidate>), YoloError> {
        let letterbox = Letterbox::fit(bgr.cols(), bgr.rows(), self.config.input_px);
        let boxed = letterbox.apply(bgr)?;
        let side = letterbox.input_px;
        let blob = dnn::blob_from_image(
            &boxed,
            1.0 / 255.0,
            Size::new(side, side),
            Scalar::default(),
            true,
            false,
            CV_32F,
        )?;
        self.net.set_input_def(&blob)?;
        let output = self.net.forward_single_def()?;
        let shape: Vec<i32> = (0..output.dims())
            .map(|i| output.mat_size().get(i))
            .collect::<Result<_, _>>()?;
        let dims = match shape[..] {
            [1, a, b] if a > 0 && b > 0 => [a as usize, b as usize],
            _ => return Err(YoloError::Shape(shape)),
        };
        let values: Vec<f32> = output
            .data_bytes()?
            .chunks_exact(4)
            .map(|b| f32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let found = decode(&values, dims, &self.config)?;
        Ok((
            letterbox,
            suppress(found, self.config.nms_iou, self.config.max_detections),
        ))
    }

    /// The boxes of `bgr`, best first, in its pixels.
    pub fn detect(
        &mut self,
        bgr: &(impl MatTraitConst + ToInputArray),
    ) -> Result<Vec<Blob>, DetectError> {
        if bgr.typ() != CV_8UC3 {
            return Err(DetectError::NotBgr(bgr.typ()));
        }
        let (letterbox, found) = self.run(bgr)?;
        let (w, h) = (bgr.cols() as f32 - 0.5, bgr.rows() as f32 - 0.5);
        let clamp = |[x, y]: [f32; 2]| [x.clamp(-0.5, w), y.clamp(-0.5, h)];
        Ok(found
            .into_iter()
            .map(|c| {
                let half = [c.size_px[0] / 2.0, c.size_px[1] / 2.0];
                let min_px =
                    clamp(letterbox.to_frame([c.centre_px[0] - half[0], c.centre_px[1] - half[1]]));
                let max_px =
                    clamp(letterbox.to_frame([c.centre_px[0] + half[0], c.centre_px[1] + half[1]]));
                Blob {
                    centre_px: [(min_px[0] + max_px[0]) / 2.0, (min_px[1] + max_px[1]) / 2.0],
                    area_px: (max_px[0] - min_px[0]) * (max_px[1] - min_px[1]),
                    min_px,
                    max_px,
                    confidence: c.score.clamp(0.0, 1.0),
                    class_id: c.class_id,
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests;
