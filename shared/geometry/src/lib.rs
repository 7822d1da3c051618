//! Visual geolocation (paper 3.1, eqs 4-9): from a pixel to a point on the ground, in local NED
//! and WGS84, with the platform features the error model needs.
//!
//! | paper | here |
//! |---|---|
//! | eq 4, pixel to angles (no distortion, principal point at the centre) | [`CameraModel::ray_in_cam`] (with OpenCV's distortion model; eq 4 is the special case [`CameraModel::ideal`]) |
//! | eq 5, the target in the camera frame | `ray_in_cam` times the range |
//! | eq 7, gimbal joint rotations | [`frames::base_from_cam`] |
//! | eq 6, camera -> body (mount, lever arm P_delta) -> world | [`Geolocator::ray_in_ned`] |
//! | eqs 8-9, scaling the ray to the ground | [`ground::Ground::intersect`] |
//! | features of eqs 15-16: w_p, w_g, h, alpha, v | [`features::platform_features`] |
//!
//! Frames: local NED at a home point; body FRD; the camera is OpenCV's optical frame (x right,
//! y down, z along the optical axis). At gimbal yaw 0 and tilt 0 the optical axis points down
//! the base's z axis and the top of the image points to the nose.

pub mod calibration;
mod camera;
pub mod features;
pub mod frames;
pub mod geodesy;
mod geolocator;
pub mod ground;
pub mod history;
pub mod request;

pub use camera::{CameraError, CameraModel, Distortion};
pub use frames::{GimbalJoints, Mount};
pub use geolocator::{GeolocateError, Geolocator, GroundFix, Pose};
