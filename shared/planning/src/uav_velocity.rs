//! The UAV's velocity the payload is thrown with: a straight line through the autopilot's
//! readings of the last window, at the newest. A reading's own noise (the GPS's) is not the
//! vehicle's motion: thrown with the payload, a single reading's 0.05 m/s over a 2 s fall is
//! 0.1 m of miss along the track, and a lateral offset the planner believes in but the impact
//! does not show. A line rather than a mean, because a mean lags a vehicle that speeds up or
//! brakes (1.1 m/s behind one braking at the release, a 2.9 m miss, in the envelope at 30 m).

use nalgebra::Vector3;
use trackdrop_messages::UavState;

use crate::line::{Line, Window};

/// The velocity at the newest reading, and how well the line knows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub velocity_ned_m_s: Vector3<f64>,
    /// Per horizontal axis, the line's standard error at the newest reading, from its
    /// residuals: a reading's noise over the readings' number when the vehicle flies steady
    /// or speeds up evenly, and the misfit when its acceleration changes (a vehicle settling
    /// onto a new speed). Zero while the window holds too few readings to say.
    pub sigma_m_s: f64,
}

pub struct UavVelocity {
    window: Window,
}

impl UavVelocity {
    /// Over the readings of the last `window_s`; 0 keeps the newest reading alone.
    pub fn new(window_s: f64) -> Self {
        Self {
            window: Window::new(window_s),
        }
    }

    /// Takes a reading once (the same state seen again at the next step adds nothing) and
    /// returns the line's velocity at it; the reading itself while the window holds fewer
    /// than three.
    pub fn push(&mut self, uav: &UavState) -> Estimate {
        let stamp = uav.header.stamp_ns;
        self.window.push(stamp, Vector3::from(uav.velocity_ned_m_s));
        let samples = self.window.samples();
        let n = samples.len();
        let Some(line) = Some(samples)
            .filter(|_| n >= 3)
            .and_then(|s| Line::through(s.iter()))
        else {
            return Estimate {
                velocity_ned_m_s: Vector3::from(uav.velocity_ned_m_s),
                sigma_m_s: 0.0,
            };
        };
        let squares: f64 = samples
            .iter()
            .map(|(t, v)| (v - line.at(*t)).xy().norm_squared())
            .sum();
        // Per axis: the two horizontal axes' residuals pooled.
        let residual_var = squares / (2.0 * (n - 2) as f64);
        let dt = line.since_mean_s(stamp);
        Estimate {
            velocity_ned_m_s: line.at(stamp),
            sigma_m_s: (residual_var * (1.0 / n as f64 + dt * dt / line.stt)).sqrt(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(stamp_ns: u64, vx: f64) -> UavState {
        let mut u = UavState {
            velocity_ned_m_s: [vx, 0.0, 0.0],
            ..Default::default()
        };
        u.header.stamp_ns = stamp_ns;
        u
    }

    #[test]
    fn steady_readings_average_out_and_a_braking_vehicle_is_not_lagged() {
        let ms = 1_000_000;
        let mut steady = UavVelocity::new(1.0);
        let mut braking = UavVelocity::new(1.0);
        let (mut v_steady, mut v_braking) = (None, None);
        for k in 0..=40u64 {
            let t = k as f64 * 0.05;
            // +-0.05 m/s of reading noise around 6 m/s; braking at 2.5 m/s^2 from 6 m/s.
            let noise = if k % 2 == 0 { 0.05 } else { -0.05 };
            v_steady = Some(steady.push(&reading(k * 50 * ms, 6.0 + noise)));
            v_braking = Some(braking.push(&reading(k * 50 * ms, 6.0 - 2.5 * t)));
            // Seen again at the next planning step: counted once.
            assert_eq!(
                Some(steady.push(&reading(k * 50 * ms, 6.0 + noise))),
                v_steady
            );
        }
        let (steady_v, braking_v) = (v_steady.unwrap(), v_braking.unwrap());
        assert!(
            (steady_v.velocity_ned_m_s.x - 6.0).abs() < 0.01,
            "{steady_v:?}"
        );
        assert!(
            (braking_v.velocity_ned_m_s.x - 1.0).abs() < 1e-9,
            "{braking_v:?}"
        );
        // 0.05 m/s per reading on one of two axes (0.035 pooled), at the end of a 21-reading
        // line: sqrt(1/21 + 0.5^2 / 1.925) of it, 0.0145.
        assert!((steady_v.sigma_m_s - 0.0145).abs() < 0.002, "{steady_v:?}");
        assert!(braking_v.sigma_m_s < 1e-9);
        // The readings of the last second alone: 21 of them.
        assert_eq!(steady.window.samples().len(), 21);
    }

    #[test]
    fn a_vehicle_settling_onto_a_new_speed_is_known_worse_than_a_steady_one() {
        // A first-order response from 6 to 2 m/s (time constant 0.5 s) in the window.
        let mut settling = UavVelocity::new(1.0);
        let mut last = None;
        for k in 0..=20u64 {
            let t = k as f64 * 0.05;
            let v = 2.0 + 4.0 * (-t / 0.5).exp();
            last = Some(settling.push(&reading(k * 50_000_000, v)));
        }
        let e = last.unwrap();
        // Its line misses the curve, and its residuals say it is known worse: over five
        // times the steady vehicle's figure (0.0145), though short of the miss itself
        // (0.42 m/s), which is why the planner never releases while it falls back.
        let truth = 2.0 + 4.0 * (-2.0f64).exp();
        assert!(e.sigma_m_s > 0.07, "{e:?}");
        assert!((e.velocity_ned_m_s.x - truth).abs() < 0.5, "{e:?}");
    }

    #[test]
    fn without_a_window_the_newest_reading_alone_counts() {
        let mut v = UavVelocity::new(0.0);
        v.push(&reading(1, 6.0));
        assert_eq!(v.push(&reading(2, 4.0)).velocity_ned_m_s.x, 4.0);
    }
}
