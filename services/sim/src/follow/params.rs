//! What the world must know of a simulated autopilot's own settings, read with
//! PARAM_REQUEST_READ: how fast its clock runs and the air its vehicle flies in. ArduPilot
//! SITL's names and meanings (`libraries/SITL/SITL.cpp`, `SIM_Aircraft.cpp`
//! `Aircraft::update_wind`, `AP_HAL_SITL/SITL_State.cpp`): SIM_WIND_DIR is where the wind
//! comes from, degrees from true north, SIM_WIND_DIR_Z its angle up from the horizontal, the
//! air moving at `-SIM_WIND_SPD (cos dir cos z, sin dir cos z, sin z)` in NED (the physics
//! flies the vehicle through `velocity - wind_ef`); SIM_WIND_T 1
//! keeps it the same at every height (0, the default, weakens it as the square root of the
//! height under SIM_WIND_T_ALT).

use std::collections::BTreeMap;

use mavlink::dialects::ardupilotmega::{MavMessage, PARAM_REQUEST_READ_DATA, PARAM_VALUE_DATA};
use nalgebra::Vector3;

pub const SPEEDUP: &str = "SIM_SPEEDUP";
pub const WIND_SPEED: &str = "SIM_WIND_SPD";
pub const WIND_FROM: &str = "SIM_WIND_DIR";
pub const WIND_UP: &str = "SIM_WIND_DIR_Z";
pub const WIND_TURBULENCE: &str = "SIM_WIND_TURB";
pub const WIND_PROFILE: &str = "SIM_WIND_T";
const NAMES: [&str; 6] = [
    SPEEDUP,
    WIND_SPEED,
    WIND_FROM,
    WIND_UP,
    WIND_TURBULENCE,
    WIND_PROFILE,
];
/// SIM_WIND_T's "no limit": the same wind at every height.
const UNIFORM_PROFILE: f32 = 1.0;
const ASK_EVERY_NS: u64 = 1_000_000_000;
const ATTEMPTS: u32 = 5;

/// The simulated air, as the autopilot's physics has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutopilotAir {
    pub mean_ned_m_s: Vector3<f64>,
    pub turbulence: f64,
}

/// What the parameters say, once every one is answered or given up.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// A simulator in real time, with this air.
    Simulated(AutopilotAir),
    /// No SIM_ parameters: not a simulator the world can check (a real vehicle, another
    /// autopilot).
    Unknown,
    /// The world cannot follow it: why.
    Refused(String),
}

#[derive(Debug, Default)]
pub struct SitlParams {
    values: BTreeMap<&'static str, f32>,
    asked: BTreeMap<&'static str, (u64, u32)>,
}

impl SitlParams {
    /// Keeps a PARAM_VALUE that answers one of ours; false for any other.
    pub fn answered(&mut self, value: &PARAM_VALUE_DATA) -> bool {
        let Ok(id) = value.param_id.to_str() else {
            return false;
        };
        match NAMES.iter().find(|n| **n == id) {
            Some(name) => {
                self.values.insert(name, value.param_value);
                true
            }
            None => false,
        }
    }

    /// The requests due now: each parameter not answered, once a second, five times at most.
    pub fn requests(&mut self, now_ns: u64, system: u8, component: u8) -> Vec<MavMessage> {
        let mut out = Vec::new();
        for name in NAMES {
            if self.values.contains_key(name) {
                continue;
            }
            let (at, tries) = self.asked.get(name).copied().unwrap_or((0, 0));
            if tries >= ATTEMPTS || (tries > 0 && now_ns < at + ASK_EVERY_NS) {
                continue;
            }
            self.asked.insert(name, (now_ns, tries + 1));
            out.push(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: system,
                target_component: component,
                param_id: name.into(),
            }));
        }
        out
    }

    /// A parameter that is neither answered nor given up (out of attempts, the last one's
    /// second over).
    fn pending(&self, name: &str, now_ns: u64) -> bool {
        if self.values.contains_key(name) {
            return false;
        }
        let (at, tries) = self.asked.get(name).copied().unwrap_or((0, 0));
        tries < ATTEMPTS || now_ns < at + ASK_EVERY_NS
    }

    /// `None` while any parameter is pending.
    pub fn verdict(&self, now_ns: u64) -> Option<Verdict> {
        if NAMES.iter().any(|name| self.pending(name, now_ns)) {
            return None;
        }
        let Some(&speedup) = self.values.get(SPEEDUP) else {
            return Some(Verdict::Unknown);
        };
        if speedup != 1.0 {
            return Some(Verdict::Refused(format!(
                "the autopilot simulates at {speedup} times real time (SIM_SPEEDUP, --speedup): \
                 the services stamp with this machine's clock, so the world follows real time \
                 only; start it with --speedup 1"
            )));
        }
        let value = |name| f64::from(self.values.get(name).copied().unwrap_or(0.0));
        let speed = value(WIND_SPEED);
        let profile = self.values.get(WIND_PROFILE);
        if speed > 0.0 && profile != Some(&UNIFORM_PROFILE) {
            let profile = profile.map_or("unanswered".into(), |p| p.to_string());
            return Some(Verdict::Refused(format!(
                "the autopilot's wind changes with height (SIM_WIND_T {profile}), the world's is \
                 the same at every height: set SIM_WIND_T 1"
            )));
        }
        let (from, up) = (value(WIND_FROM).to_radians(), value(WIND_UP).to_radians());
        // Already NED: an updraft (SIM_WIND_DIR_Z 90) comes out as -speed down.
        let mean_ned_m_s =
            -Vector3::new(from.cos() * up.cos(), from.sin() * up.cos(), up.sin()) * speed;
        Some(Verdict::Simulated(AutopilotAir {
            mean_ned_m_s,
            turbulence: value(WIND_TURBULENCE),
        }))
    }
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::ardupilotmega::MavParamType;

    use super::*;

    fn value(name: &str, v: f32) -> PARAM_VALUE_DATA {
        PARAM_VALUE_DATA {
            param_value: v,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            ..Default::default()
        }
    }

    fn answer_all(params: &mut SitlParams, values: &[(&str, f32)]) {
        for (name, v) in values {
            assert!(params.answered(&value(name, *v)));
        }
    }

    #[test]
    fn a_west_wind_blows_the_payload_east() {
        let mut params = SitlParams::default();
        assert_eq!(params.requests(0, 1, 1).len(), 6);
        assert_eq!(params.verdict(0), None);
        answer_all(
            &mut params,
            &[
                (SPEEDUP, 1.0),
                (WIND_SPEED, 4.0),
                (WIND_FROM, 270.0),
                (WIND_UP, 0.0),
                (WIND_TURBULENCE, 0.0),
                (WIND_PROFILE, 1.0),
            ],
        );
        let Some(Verdict::Simulated(air)) = params.verdict(1) else {
            panic!("{:?}", params.verdict(1));
        };
        assert!((air.mean_ned_m_s - Vector3::new(0.0, 4.0, 0.0)).norm() < 1e-6);
        assert!(params.requests(2_000_000_000, 1, 1).is_empty());
    }

    #[test]
    fn a_fast_clock_or_a_height_profile_is_refused() {
        let mut fast = SitlParams::default();
        answer_all(
            &mut fast,
            &[
                (SPEEDUP, 5.0),
                (WIND_SPEED, 0.0),
                (WIND_FROM, 180.0),
                (WIND_UP, 0.0),
                (WIND_TURBULENCE, 0.0),
                (WIND_PROFILE, 0.0),
            ],
        );
        assert!(
            matches!(fast.verdict(0), Some(Verdict::Refused(why)) if why.contains("--speedup 1"))
        );
        let mut profiled = SitlParams::default();
        answer_all(
            &mut profiled,
            &[
                (SPEEDUP, 1.0),
                (WIND_SPEED, 3.0),
                (WIND_FROM, 180.0),
                (WIND_UP, 0.0),
                (WIND_TURBULENCE, 0.0),
                (WIND_PROFILE, 0.0),
            ],
        );
        assert!(
            matches!(profiled.verdict(0), Some(Verdict::Refused(why)) if why.contains("SIM_WIND_T 1"))
        );
    }

    #[test]
    fn an_autopilot_without_sim_parameters_is_asked_five_times_then_unknown() {
        let mut params = SitlParams::default();
        let mut sent = 0;
        for second in 0..10u64 {
            let now = second * ASK_EVERY_NS;
            sent += params.requests(now, 1, 1).len();
            if second < 5 {
                assert_eq!(params.verdict(now), None);
            }
        }
        assert_eq!(sent, 6 * ATTEMPTS as usize);
        assert_eq!(params.verdict(10 * ASK_EVERY_NS), Some(Verdict::Unknown));
    }
}
