//! What the detector sees and where the geolocator puts it on the ground.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, BoundedVec, Header};

pub const MAX_DETECTIONS: usize = 16;

/// One box in pixel coordinates of the frame it came from (x right, y down).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Detection {
    pub min_px: [f32; 2],
    pub max_px: [f32; 2],
    /// The point the geolocator casts, usually the box centre.
    pub centre_px: [f32; 2],
    pub confidence: f32,
    pub class_id: u32,
}

/// All detections of one frame; `header.stamp_ns` is the frame's capture time.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Detections {
    pub header: Header,
    pub frame_seq: u64,
    pub image_width_px: u32,
    pub image_height_px: u32,
    pub detections: BoundedVec<Detection, MAX_DETECTIONS>,
}

/// The platform-state features of the paper's error model (eqs 15-16).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct PlatformFeatures {
    /// UAV pitch rate w_p.
    pub pitch_rate_rad_s: f64,
    /// Magnitude of the gimbal joint rates w_g.
    pub gimbal_rate_rad_s: f64,
    /// Height above the ground h.
    pub height_m: f64,
    /// Elevation of the line of sight above the ground plane, alpha.
    pub los_elevation_rad: f64,
    /// Ground speed v.
    pub ground_speed_m_s: f64,
}

/// A detection cast onto the ground; `header.stamp_ns` is the frame's capture time.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Observation {
    pub header: Header,
    pub frame_seq: u64,
    pub point_ned_m: [f64; 3],
    /// Where the camera was: the line of sight runs from here to the point (filters with a
    /// bearing measurement, such as the EKF baseline, need it).
    pub camera_ned_m: [f64; 3],
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    pub altitude_amsl_m: f64,
    pub features: PlatformFeatures,
    pub confidence: f32,
    pub class_id: u32,
}

impl_message!(Detections, Observation);
