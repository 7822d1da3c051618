//! An external vehicle's path as it is reported: true states and gimbal joints, each stamped
//! on the companion's clock, and the pose between them. The camera renders an exposure from
//! the pose at its instant and the payload falls from the state at the gripper's instant, so
//! both are interpolated between the reports that bracket them, never taken from the last.

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};
use trackdrop_control::{Rates, ServoState};
use trackdrop_geometry::frames::wrap_pi;
use trackdrop_geometry::{GimbalJoints, Pose};

use crate::vehicle::VehicleState;

/// The vehicle as its physics had it at `t_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueState {
    pub t_ns: u64,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub ned_from_body: UnitQuaternion<f64>,
    pub body_rates_rad_s: Vector3<f64>,
}

impl TrueState {
    /// As the simulator's own vehicle would have it, for the truth topic (no thrust axis or
    /// vibration apart from the attitude: an external physics does not say).
    pub fn vehicle(&self) -> VehicleState {
        VehicleState {
            position_ned_m: self.position_ned_m,
            velocity_ned_m_s: self.velocity_ned_m_s,
            acceleration_ned_m_s2: Vector3::zeros(),
            yaw_rad: self.ned_from_body.euler_angles().2,
            vibration_walk_rad: (0.0, 0.0),
            ned_from_thrust: self.ned_from_body,
            ned_from_body: self.ned_from_body,
            body_rates_rad_s: self.body_rates_rad_s,
        }
    }
}

/// The gimbal's joints at `t_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSample {
    pub t_ns: u64,
    pub joints: GimbalJoints,
    pub roll_rad: f64,
}

/// How far past the last report a state may be extrapolated (a report or two late at 50 Hz,
/// not a stalled link).
pub const MAX_EXTRAPOLATION_NS: u64 = 100_000_000;
/// Reports are kept this long: long enough for a late servo report or exposure.
const KEEP_NS: u64 = 3_000_000_000;

#[derive(Debug, Default)]
pub struct PlatformTrack {
    states: VecDeque<TrueState>,
    joints: VecDeque<JointSample>,
}

/// Where `t` falls between `a` and `b`, in 0..=1.
fn fraction(a: u64, b: u64, t: u64) -> f64 {
    if b <= a {
        return 1.0;
    }
    (t.saturating_sub(a) as f64 / (b - a) as f64).clamp(0.0, 1.0)
}

/// The pair of samples around `t_ns` (or the last two, or the last alone).
fn bracket<T>(samples: &VecDeque<T>, t_ns: u64, time: impl Fn(&T) -> u64) -> Option<(&T, &T)> {
    let after = samples.partition_point(|s| time(s) < t_ns);
    match (after.checked_sub(1), samples.get(after)) {
        (Some(i), Some(b)) => Some((&samples[i], b)),
        (None, Some(b)) => Some((b, b)),
        (Some(i), None) => Some((&samples[i.saturating_sub(1)], &samples[i])),
        (None, None) => None,
    }
}

impl PlatformTrack {
    /// Keeps a state; one older than the newest is out of order and dropped.
    pub fn push_state(&mut self, state: TrueState) -> bool {
        if self.states.back().is_some_and(|s| s.t_ns >= state.t_ns) {
            return false;
        }
        self.states.push_back(state);
        while self
            .states
            .front()
            .is_some_and(|s| s.t_ns + KEEP_NS < state.t_ns)
        {
            self.states.pop_front();
        }
        true
    }

    pub fn push_joints(&mut self, sample: JointSample) -> bool {
        if self.joints.back().is_some_and(|s| s.t_ns >= sample.t_ns) {
            return false;
        }
        self.joints.push_back(sample);
        while self
            .joints
            .front()
            .is_some_and(|s| s.t_ns + KEEP_NS < sample.t_ns)
        {
            self.joints.pop_front();
        }
        true
    }

    pub fn latest_state(&self) -> Option<&TrueState> {
        self.states.back()
    }

    /// The state at `t_ns`: interpolated between the reports around it (position and velocity
    /// linearly, attitude along the shortest arc), or carried on at the last velocity for up to
    /// [`MAX_EXTRAPOLATION_NS`] past the last; `None` before the first or further past the last.
    pub fn state_at(&self, t_ns: u64) -> Option<TrueState> {
        let (a, b) = bracket(&self.states, t_ns, |s| s.t_ns)?;
        let last = self.states.back()?;
        if t_ns > last.t_ns {
            if t_ns - last.t_ns > MAX_EXTRAPOLATION_NS {
                return None;
            }
            let dt = (t_ns - last.t_ns) as f64 * 1e-9;
            return Some(TrueState {
                t_ns,
                position_ned_m: last.position_ned_m + last.velocity_ned_m_s * dt,
                ..*last
            });
        }
        if t_ns < a.t_ns {
            return None;
        }
        let f = fraction(a.t_ns, b.t_ns, t_ns);
        Some(TrueState {
            t_ns,
            position_ned_m: a.position_ned_m.lerp(&b.position_ned_m, f),
            velocity_ned_m_s: a.velocity_ned_m_s.lerp(&b.velocity_ned_m_s, f),
            ned_from_body: a
                .ned_from_body
                .try_slerp(&b.ned_from_body, f, 1e-9)
                .unwrap_or(b.ned_from_body),
            body_rates_rad_s: a.body_rates_rad_s.lerp(&b.body_rates_rad_s, f),
        })
    }

    /// The joints at `t_ns` and their rates (yaw, tilt), between the samples around it (yaw the
    /// short way round); past the newest, held still for up to [`MAX_EXTRAPOLATION_NS`] (a
    /// servo mount reports what it was told, and holds it); `None` before the first sample or
    /// further past the last.
    fn joints_at(&self, t_ns: u64) -> Option<(GimbalJoints, f64, (f64, f64))> {
        let (a, b) = bracket(&self.joints, t_ns, |s| s.t_ns)?;
        if t_ns < a.t_ns {
            return None;
        }
        if t_ns > b.t_ns {
            return (t_ns - b.t_ns <= MAX_EXTRAPOLATION_NS).then_some((
                b.joints,
                b.roll_rad,
                (0.0, 0.0),
            ));
        }
        let f = fraction(a.t_ns, b.t_ns, t_ns);
        let yaw_step = wrap_pi(b.joints.yaw_rad - a.joints.yaw_rad);
        let tilt_step = b.joints.tilt_rad - a.joints.tilt_rad;
        let joints = GimbalJoints {
            yaw_rad: wrap_pi(a.joints.yaw_rad + yaw_step * f),
            tilt_rad: a.joints.tilt_rad + tilt_step * f,
        };
        let rates = match b.t_ns - a.t_ns {
            0 => (0.0, 0.0),
            dt => {
                let dt = dt as f64 * 1e-9;
                (yaw_step / dt, tilt_step / dt)
            }
        };
        let roll = a.roll_rad + (b.roll_rad - a.roll_rad) * f;
        Some((joints, roll, rates))
    }

    /// The gimbal at `t_ns` as a servo state, and its roll.
    pub fn gimbal_at(&self, t_ns: u64) -> Option<(ServoState, f64)> {
        let (angles, roll, (yaw_rad_s, tilt_rad_s)) = self.joints_at(t_ns)?;
        let rates = Rates {
            yaw_rad_s,
            tilt_rad_s,
        };
        Some((ServoState { angles, rates }, roll))
    }

    /// The camera platform's pose at `t_ns`, when both the vehicle and the gimbal are known.
    pub fn pose_at(&self, t_ns: u64) -> Option<Pose> {
        let state = self.state_at(t_ns)?;
        let (joints, gimbal_roll_rad, joint_rates_rad_s) = self.joints_at(t_ns)?;
        Some(Pose {
            position_ned_m: state.position_ned_m,
            ned_from_body: state.ned_from_body,
            velocity_ned_m_s: state.velocity_ned_m_s,
            body_rates_rad_s: state.body_rates_rad_s,
            joints,
            gimbal_roll_rad,
            joint_rates_rad_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t_s: f64, north_m: f64, yaw_rad: f64) -> TrueState {
        TrueState {
            t_ns: (t_s * 1e9) as u64,
            position_ned_m: Vector3::new(north_m, 0.0, -20.0),
            velocity_ned_m_s: Vector3::new(3.0, 0.0, 0.0),
            ned_from_body: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            body_rates_rad_s: Vector3::new(0.0, 0.0, 0.5),
        }
    }

    #[test]
    fn between_two_reports_the_state_is_on_the_line_and_the_arc() {
        let mut track = PlatformTrack::default();
        track.push_state(state(1.0, 10.0, 0.2));
        track.push_state(state(1.02, 10.06, 0.21));
        let s = track.state_at(1_005_000_000).unwrap();
        assert!((s.position_ned_m.x - 10.015).abs() < 1e-9);
        let (_, _, yaw) = s.ned_from_body.euler_angles();
        assert!((yaw - 0.2025).abs() < 1e-9, "{yaw}");
    }

    #[test]
    fn past_the_last_report_it_carries_on_briefly_then_knows_nothing() {
        let mut track = PlatformTrack::default();
        assert_eq!(track.state_at(0), None);
        track.push_state(state(1.0, 10.0, 0.0));
        let ahead = track.state_at(1_050_000_000).unwrap();
        assert!((ahead.position_ned_m.x - 10.15).abs() < 1e-9);
        assert_eq!(track.state_at(1_200_000_000), None);
        // Before the first report there is nothing to say either.
        assert_eq!(track.state_at(900_000_000), None);
    }

    #[test]
    fn out_of_order_reports_are_dropped() {
        let mut track = PlatformTrack::default();
        assert!(track.push_state(state(1.0, 10.0, 0.0)));
        assert!(!track.push_state(state(0.98, 9.0, 0.0)));
        assert!(!track.push_state(state(1.0, 9.0, 0.0)));
        assert_eq!(track.latest_state().unwrap().position_ned_m.x, 10.0);
    }

    #[test]
    fn the_pose_needs_the_gimbal_too_and_takes_its_rates_from_the_samples() {
        let mut track = PlatformTrack::default();
        track.push_state(state(1.0, 10.0, 0.0));
        track.push_state(state(1.1, 10.3, 0.0));
        assert_eq!(track.pose_at(1_050_000_000), None);
        for (t_s, yaw) in [(1.0, 0.1), (1.1, 0.2)] {
            track.push_joints(JointSample {
                t_ns: (t_s * 1e9) as u64,
                joints: GimbalJoints {
                    yaw_rad: yaw,
                    tilt_rad: 0.5,
                },
                roll_rad: 0.0,
            });
        }
        let pose = track.pose_at(1_050_000_000).unwrap();
        assert!((pose.joints.yaw_rad - 0.15).abs() < 1e-9);
        assert!((pose.joint_rates_rad_s.0 - 1.0).abs() < 1e-6);
        assert_eq!(pose.joint_rates_rad_s.1, 0.0);
        // Past the last sample the gimbal holds still, briefly, then is not known.
        let held = track.pose_at(1_150_000_000).unwrap();
        assert_eq!(held.joints.yaw_rad, 0.2);
        assert_eq!(held.joint_rates_rad_s, (0.0, 0.0));
        track.push_state(state(1.3, 10.9, 0.0));
        assert_eq!(track.pose_at(1_250_000_000), None);
        assert_eq!(track.pose_at(990_000_000), None);
    }

    #[test]
    fn a_pan_across_the_back_goes_the_short_way_round() {
        let mut track = PlatformTrack::default();
        for (t_s, yaw) in [(1.0, 3.1), (1.1, -3.1)] {
            track.push_joints(JointSample {
                t_ns: (t_s * 1e9) as u64,
                joints: GimbalJoints {
                    yaw_rad: yaw,
                    tilt_rad: 0.5,
                },
                roll_rad: 0.0,
            });
        }
        let (gimbal, _) = track.gimbal_at(1_050_000_000).unwrap();
        // Through pi, not through 0: 2 pi - 6.2 rad in 0.1 s.
        assert!(
            gimbal.angles.yaw_rad.abs() > 3.1,
            "{}",
            gimbal.angles.yaw_rad
        );
        let rate = (2.0 * std::f64::consts::PI - 6.2) / 0.1;
        assert!(
            (gimbal.rates.yaw_rad_s - rate).abs() < 1e-6,
            "{}",
            gimbal.rates.yaw_rad_s
        );
    }
}
