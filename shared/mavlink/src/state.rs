//! The vehicle's state from ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT: one
//! `UavState` per ATTITUDE, with the latest position carried to the attitude's time.

use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};
use trackdrop_messages::{AltitudeSource, UavState};

use crate::units::{deg_from_deg_e7, m_from_mm};
use crate::Rejected;

/// The attitude of a `UavState`, `ned_from_body`.
pub fn ned_from_body(uav: &UavState) -> UnitQuaternion<f64> {
    let [w, x, y, z] = uav.ned_from_body_wxyz;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
}

/// The heading of a `UavState`, from north, positive east.
pub fn heading_rad(uav: &UavState) -> f64 {
    ned_from_body(uav).euler_angles().2
}

/// Collects the state messages and emits a `UavState` per ATTITUDE, with the latest position
/// carried to the attitude's time along its velocity.
#[derive(Default)]
pub struct StateAssembler {
    local: Option<(u64, LOCAL_POSITION_NED_DATA)>,
    global: Option<GLOBAL_POSITION_INT_DATA>,
    attitude: Option<UnitQuaternion<f64>>,
    /// How old a position may be when it is carried to an attitude.
    pub max_position_age_ns: u64,
}

impl StateAssembler {
    pub fn new(max_position_age_ns: u64) -> Self {
        Self {
            max_position_age_ns,
            ..Default::default()
        }
    }

    pub fn local_position(
        &mut self,
        stamp_ns: u64,
        p: &LOCAL_POSITION_NED_DATA,
    ) -> Result<(), Rejected> {
        let finite = [p.x, p.y, p.z, p.vx, p.vy, p.vz]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(Rejected::NotFinite("LOCAL_POSITION_NED"));
        }
        self.local = Some((stamp_ns, p.clone()));
        Ok(())
    }

    pub fn global_position(&mut self, p: &GLOBAL_POSITION_INT_DATA) {
        self.global = Some(p.clone());
    }

    pub fn attitude(&mut self, stamp_ns: u64, a: &ATTITUDE_DATA) -> Result<UavState, Rejected> {
        let values = [
            a.roll,
            a.pitch,
            a.yaw,
            a.rollspeed,
            a.pitchspeed,
            a.yawspeed,
        ];
        if !values.iter().all(|v| v.is_finite()) {
            return Err(Rejected::NotFinite("ATTITUDE"));
        }
        let q = UnitQuaternion::from_euler_angles(
            f64::from(a.roll),
            f64::from(a.pitch),
            f64::from(a.yaw),
        );
        self.attitude = Some(q);
        let Some((position_ns, p)) = &self.local else {
            return Err(Rejected::NoPosition);
        };
        if stamp_ns.abs_diff(*position_ns) > self.max_position_age_ns {
            return Err(Rejected::NoPosition);
        }
        let dt = (stamp_ns as f64 - *position_ns as f64) * 1e-9;
        let v = Vector3::new(p.vx, p.vy, p.vz).cast::<f64>();
        let position = Vector3::new(p.x, p.y, p.z).cast::<f64>() + v * dt;
        let mut state = UavState {
            position_ned_m: position.into(),
            velocity_ned_m_s: v.into(),
            ned_from_body_wxyz: [q.w, q.i, q.j, q.k],
            body_rates_rad_s: [a.rollspeed, a.pitchspeed, a.yawspeed].map(f64::from),
            height_above_ground_m: -position.z,
            altitude_source: AltitudeSource::Fused,
            ..Default::default()
        };
        state.header.stamp_ns = stamp_ns;
        if let Some(g) = &self.global {
            state.latitude_deg = deg_from_deg_e7(g.lat);
            state.longitude_deg = deg_from_deg_e7(g.lon);
            state.altitude_amsl_m = m_from_mm(g.alt);
            state.height_above_ground_m = m_from_mm(g.relative_alt) - v.z * dt;
        }
        Ok(state)
    }

    /// The latest attitude, `ned_from_body`.
    pub fn ned_from_body(&self) -> Option<UnitQuaternion<f64>> {
        self.attitude
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_state_carries_the_position_to_the_attitudes_time() {
        let mut assembler = StateAssembler::new(100_000_000);
        let attitude = ATTITUDE_DATA {
            pitchspeed: 0.3,
            ..Default::default()
        };
        assert_eq!(assembler.attitude(0, &attitude), Err(Rejected::NoPosition));
        assembler
            .local_position(
                1_000_000_000,
                &LOCAL_POSITION_NED_DATA {
                    x: 10.0,
                    z: -20.0,
                    vx: 2.0,
                    ..Default::default()
                },
            )
            .unwrap();
        let state = assembler.attitude(1_050_000_000, &attitude).unwrap();
        assert!((state.position_ned_m[0] - 10.1).abs() < 1e-6);
        assert!((state.height_above_ground_m - 20.0).abs() < 1e-6);
        assert_eq!(state.body_rates_rad_s[1] as f32, 0.3);
        assert_eq!(state.header.stamp_ns, 1_050_000_000);
        // Too old a position is not carried.
        assert_eq!(
            assembler.attitude(1_200_000_001, &attitude),
            Err(Rejected::NoPosition)
        );
        let broken = ATTITUDE_DATA {
            roll: f32::NAN,
            ..attitude
        };
        assert_eq!(
            assembler.attitude(1_050_000_000, &broken),
            Err(Rejected::NotFinite("ATTITUDE"))
        );
    }
}
