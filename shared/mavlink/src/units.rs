//! MAVLink's units and angle conventions against trackdrop's, in one place: gimbal pitch from
//! the horizon (negative down) against tilt from nadir, and the scaled integers of the
//! `*_INT` messages (degrees times 1e7, millimetres, centimetres per second).

use std::f64::consts::FRAC_PI_2;

/// Gimbal pitch from the horizon (MAVLink, negative down) to tilt from nadir (trackdrop).
pub fn tilt_from_pitch(pitch_rad: f64) -> f64 {
    pitch_rad + FRAC_PI_2
}

/// Tilt from nadir (trackdrop) to gimbal pitch from the horizon (MAVLink).
pub fn pitch_from_tilt(tilt_rad: f64) -> f64 {
    tilt_rad - FRAC_PI_2
}

/// A latitude or longitude in degrees times 1e7 (GLOBAL_POSITION_INT, HOME_POSITION, ...).
pub fn deg_from_deg_e7(deg_e7: i32) -> f64 {
    f64::from(deg_e7) * 1e-7
}

/// Degrees to degrees times 1e7, rounded; `None` outside the i32 range or non-finite.
pub fn deg_e7_from_deg(deg: f64) -> Option<i32> {
    let scaled = (deg * 1e7).round();
    (scaled.is_finite() && scaled.abs() <= f64::from(i32::MAX)).then_some(scaled as i32)
}

pub fn m_from_mm(mm: i32) -> f64 {
    f64::from(mm) * 1e-3
}

/// Metres to millimetres, rounded and saturated at the i32 range.
pub fn mm_from_m(m: f64) -> i32 {
    (m * 1e3).round() as i32
}

/// Metres per second to centimetres per second, rounded and saturated at the i16 range.
pub fn cm_s_from_m_s(m_s: f64) -> i16 {
    (m_s * 100.0).round() as i16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_down_is_pitch_minus_ninety_and_tilt_zero() {
        assert_eq!(tilt_from_pitch(-FRAC_PI_2), 0.0);
        assert_eq!(pitch_from_tilt(0.0), -FRAC_PI_2);
        let tilt = 0.7;
        assert!((tilt_from_pitch(pitch_from_tilt(tilt)) - tilt).abs() < 1e-15);
    }

    #[test]
    fn scaled_integers_round_trip_to_their_resolution() {
        let lat = -35.363_261_1;
        let e7 = deg_e7_from_deg(lat).unwrap();
        assert_eq!(e7, -353_632_611);
        assert!((deg_from_deg_e7(e7) - lat).abs() < 1e-7);
        assert_eq!(deg_e7_from_deg(f64::NAN), None);
        assert_eq!(deg_e7_from_deg(400.0), None);
        assert_eq!(mm_from_m(584.09), 584_090);
        assert!((m_from_mm(584_090) - 584.09).abs() < 1e-12);
        assert_eq!(cm_s_from_m_s(-3.004), -300);
    }
}
