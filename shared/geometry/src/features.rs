//! The platform features of the error model (paper eqs 15-16): UAV pitch rate w_p, gimbal rate
//! w_g, height h, line-of-sight elevation alpha and ground speed v.

use nalgebra::{Unit, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Features {
    pub pitch_rate_rad_s: f64,
    pub gimbal_rate_rad_s: f64,
    pub height_m: f64,
    pub los_elevation_rad: f64,
    pub ground_speed_m_s: f64,
}

/// `body_rates_rad_s` are (p, q, r) about the body FRD axes; the pitch-rate feature is |q|, as
/// the model predicts an error magnitude from rate magnitudes (like the gimbal's). The line of
/// sight's elevation is the angle of the ray from the target up to the camera above the ground
/// plane, i.e. the ray's depression below the horizon.
pub fn platform_features(
    body_rates_rad_s: &Vector3<f64>,
    gimbal_rates_rad_s: (f64, f64),
    height_m: f64,
    ray_in_ned: &Unit<Vector3<f64>>,
    velocity_ned_m_s: &Vector3<f64>,
) -> Features {
    Features {
        pitch_rate_rad_s: body_rates_rad_s.y.abs(),
        gimbal_rate_rad_s: gimbal_rates_rad_s.0.hypot(gimbal_rates_rad_s.1),
        height_m,
        los_elevation_rad: ray_in_ned.z.clamp(-1.0, 1.0).asin(),
        ground_speed_m_s: velocity_ned_m_s.xy().norm(),
    }
}
