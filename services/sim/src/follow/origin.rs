//! Where the scene sits on the autopilot's earth: the EKF origin (GPS_GLOBAL_ORIGIN) places
//! it, HOME_POSITION checks its ground, and SIM_STATE's truth is put into it.

use mavlink::dialects::ardupilotmega::{
    GPS_GLOBAL_ORIGIN_DATA, HOME_POSITION_DATA, SIM_STATE_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_mavlink::units::{deg_from_deg_e7, m_from_mm};
use trackdrop_sim::track::TrueState;

use super::{Event, Follower};

impl Follower {
    pub(super) fn place(&mut self, o: &GPS_GLOBAL_ORIGIN_DATA, events: &mut Vec<Event>) {
        let origin = Wgs84 {
            latitude_deg: deg_from_deg_e7(o.latitude),
            longitude_deg: deg_from_deg_e7(o.longitude),
            altitude_m: m_from_mm(o.altitude),
        };
        match &self.origin {
            None => {
                self.origin = Some(Home(origin));
                events.push(Event::Origin(origin));
            }
            Some(home) => {
                let moved = home.to_ned(&origin).norm();
                if moved > 0.5 && !std::mem::replace(&mut self.origin_moved_said, true) {
                    events.push(Event::Notice(format!(
                        "the autopilot moved its EKF origin by {moved:.1} m; the world keeps the first"
                    )));
                }
            }
        }
    }

    pub(super) fn check_ground(&mut self, h: &HOME_POSITION_DATA, events: &mut Vec<Event>) {
        let Some(origin) = self.origin else {
            return;
        };
        if self.home_checked {
            return;
        }
        self.home_checked = true;
        let home = Wgs84 {
            latitude_deg: deg_from_deg_e7(h.latitude),
            longitude_deg: deg_from_deg_e7(h.longitude),
            altitude_m: m_from_mm(h.altitude),
        };
        let below = origin.to_ned(&home).z;
        // The scene's ground is flat at the origin's height; SITL's is at home's.
        if below.abs() > 1.0 {
            events.push(Event::Notice(format!(
                "the autopilot's home is {:.1} m {} its EKF origin: the scene's ground (at the \
                 origin's height) is off by as much",
                below.abs(),
                if below < 0.0 { "above" } else { "below" }
            )));
        }
    }
}

/// SIM_STATE as a state in the scene: its position from the integer latitude and longitude
/// (ArduPilot fills the float ones with degrees times 1e7 as well, `SITL.cpp`), its altitude
/// above mean sea level, its NED velocity and its quaternion `ned_from_body`.
pub(super) fn physics_state(s: &SIM_STATE_DATA, origin: &Home, t_ns: u64) -> Option<TrueState> {
    let values = [
        s.q1, s.q2, s.q3, s.q4, s.alt, s.vn, s.ve, s.vd, s.xgyro, s.ygyro, s.zgyro,
    ];
    if !values.iter().all(|v| v.is_finite()) {
        return None;
    }
    let (lat_e7, lon_e7) = match (s.lat_int, s.lon_int) {
        (0, 0) => (s.lat as f64, s.lon as f64),
        (lat, lon) => (f64::from(lat), f64::from(lon)),
    };
    let q = Quaternion::new(s.q1, s.q2, s.q3, s.q4).cast::<f64>();
    if (q.norm() - 1.0).abs() > 0.1 {
        return None;
    }
    let position = Wgs84 {
        latitude_deg: lat_e7 * 1e-7,
        longitude_deg: lon_e7 * 1e-7,
        altitude_m: f64::from(s.alt),
    };
    Some(TrueState {
        t_ns,
        position_ned_m: origin.to_ned(&position),
        velocity_ned_m_s: Vector3::new(s.vn, s.ve, s.vd).cast(),
        ned_from_body: UnitQuaternion::from_quaternion(q),
        body_rates_rad_s: Vector3::new(s.xgyro, s.ygyro, s.zgyro).cast(),
    })
}
