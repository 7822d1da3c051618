//! The world's truth as a bus message.

use trackdrop_messages::{PayloadPhase, SimTruth};
use trackdrop_sim::payload::Payload;
use trackdrop_sim::world::Truth;

/// `stamp` maps simulated seconds onto the bus clock.
pub fn truth_message(truth: &Truth, stamp: &impl Fn(f64) -> u64) -> SimTruth {
    let v = truth.vehicle;
    let q = v.ned_from_body;
    let mut message = SimTruth {
        target_ned_m: truth.target_ned_m.into(),
        target_velocity_ned_m_s: truth.target_velocity_ned_m_s.into(),
        uav_position_ned_m: v.position_ned_m.into(),
        uav_velocity_ned_m_s: v.velocity_ned_m_s.into(),
        uav_ned_from_body_wxyz: [q.w, q.i, q.j, q.k],
        gimbal_yaw_rad: truth.gimbal.angles.yaw_rad,
        gimbal_tilt_rad: truth.gimbal.angles.tilt_rad,
        wind_ned_m_s: truth.wind_ned_m_s.into(),
        payload_ned_m: v.position_ned_m.into(),
        miss_m: f64::NAN,
        ..Default::default()
    };
    match truth.payload {
        Payload::Carried => {}
        Payload::Falling {
            released_at_s,
            state,
            ..
        } => {
            message.payload = PayloadPhase::Falling;
            message.payload_ned_m = state.position_ned_m.into();
            message.released_at_ns = stamp(released_at_s);
        }
        Payload::Landed(impact) => {
            message.payload = PayloadPhase::Landed;
            message.payload_ned_m = impact.point_ned_m.into();
            message.target_at_impact_ned_m = impact.target_ned_m.into();
            message.miss_m = impact.miss_m;
            message.released_at_ns = stamp(impact.released_at_s);
            message.impact_at_ns = stamp(impact.time_s);
        }
    }
    message
}
