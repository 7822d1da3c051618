//! What the autopilot says of the vehicle beyond its state: landed or flying, the GNSS fix, the
//! battery, the EKF origin and home. The latest of each, for `VehicleStatus`.

use mavlink::dialects::ardupilotmega::{GpsFixType, MavLandedState, MavMessage};
use trackdrop_messages::{Battery, GeoPoint, GpsFix, LandedState, VehicleStatus};

use crate::units::{deg_from_deg_e7, m_from_mm};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleReader {
    landed: LandedState,
    gps_fix: GpsFix,
    satellites: u8,
    battery: Battery,
    ekf_origin: GeoPoint,
    home: GeoPoint,
}

impl Default for VehicleReader {
    fn default() -> Self {
        Self {
            landed: LandedState::Unknown,
            gps_fix: GpsFix::Unknown,
            satellites: u8::MAX,
            battery: Battery {
                voltage_v: f64::NAN,
                current_a: f64::NAN,
                remaining_pct: f64::NAN,
                consumed_mah: f64::NAN,
            },
            ekf_origin: GeoPoint::default(),
            home: GeoPoint::default(),
        }
    }
}

/// MAVLink's "unknown" sentinels as NaN.
fn known<T: PartialEq + Into<f64>>(value: T, unknown: T) -> f64 {
    if value == unknown {
        f64::NAN
    } else {
        value.into()
    }
}

fn point(latitude_e7: i32, longitude_e7: i32, altitude_mm: i32) -> GeoPoint {
    GeoPoint {
        known: true,
        latitude_deg: deg_from_deg_e7(latitude_e7),
        longitude_deg: deg_from_deg_e7(longitude_e7),
        altitude_amsl_m: m_from_mm(altitude_mm),
    }
}

impl VehicleReader {
    /// Takes what `message` says of the vehicle; false for a message that says nothing of it.
    pub fn read(&mut self, message: &MavMessage) -> bool {
        match message {
            // ArduPilot fills these from its first battery monitor
            // (`GCS_MAVLINK::send_sys_status`, `libraries/GCS_MAVLink/GCS_Common.cpp`).
            MavMessage::SYS_STATUS(s) => {
                self.battery.voltage_v = known(s.voltage_battery, u16::MAX) * 1e-3;
                self.battery.current_a = known(s.current_battery, -1) * 1e-2;
                self.battery.remaining_pct = known(s.battery_remaining, -1);
            }
            MavMessage::BATTERY_STATUS(b) if b.id == 0 => {
                self.battery.consumed_mah = match b.current_consumed {
                    -1 => f64::NAN,
                    mah => f64::from(mah),
                };
            }
            MavMessage::GPS_RAW_INT(g) => {
                self.gps_fix = match g.fix_type {
                    GpsFixType::GPS_FIX_TYPE_NO_GPS => GpsFix::NoGps,
                    GpsFixType::GPS_FIX_TYPE_NO_FIX => GpsFix::NoFix,
                    GpsFixType::GPS_FIX_TYPE_2D_FIX => GpsFix::Fix2d,
                    GpsFixType::GPS_FIX_TYPE_3D_FIX => GpsFix::Fix3d,
                    GpsFixType::GPS_FIX_TYPE_DGPS => GpsFix::Dgps,
                    GpsFixType::GPS_FIX_TYPE_RTK_FLOAT => GpsFix::RtkFloat,
                    GpsFixType::GPS_FIX_TYPE_RTK_FIXED => GpsFix::RtkFixed,
                    GpsFixType::GPS_FIX_TYPE_STATIC => GpsFix::Static,
                    GpsFixType::GPS_FIX_TYPE_PPP => GpsFix::Ppp,
                };
                self.satellites = g.satellites_visible;
            }
            // ArduCopter: on the ground while `land_complete` (always when disarmed), else
            // landing or taking off by its mode, else in the air
            // (`GCS_MAVLINK_Copter::landed_state`, `ArduCopter/GCS_Mavlink.cpp`).
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.landed = match e.landed_state {
                    MavLandedState::MAV_LANDED_STATE_UNDEFINED => LandedState::Unknown,
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND => LandedState::OnGround,
                    MavLandedState::MAV_LANDED_STATE_IN_AIR => LandedState::InAir,
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF => LandedState::TakingOff,
                    MavLandedState::MAV_LANDED_STATE_LANDING => LandedState::Landing,
                };
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                self.ekf_origin = point(o.latitude, o.longitude, o.altitude)
            }
            MavMessage::HOME_POSITION(h) => self.home = point(h.latitude, h.longitude, h.altitude),
            _ => return false,
        }
        true
    }

    /// Writes what is known into `status`.
    pub fn fill(&self, status: &mut VehicleStatus) {
        status.landed = self.landed;
        status.gps_fix = self.gps_fix;
        status.satellites = self.satellites;
        status.battery = self.battery;
        status.ekf_origin = self.ekf_origin;
        status.home = self.home;
    }
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::ardupilotmega::{
        BATTERY_STATUS_DATA, EXTENDED_SYS_STATE_DATA, GPS_RAW_INT_DATA, HOME_POSITION_DATA,
        SYS_STATUS_DATA,
    };

    use super::*;

    #[test]
    fn units_and_unknowns_become_si_and_nan() {
        let mut reader = VehicleReader::default();
        let mut status = VehicleStatus::default();
        reader.fill(&mut status);
        assert_eq!(status.satellites, 255);
        assert!(status.battery.voltage_v.is_nan());
        assert!(!status.home.known);
        assert!(reader.read(&MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            voltage_battery: 15_870,
            current_battery: 1_234,
            battery_remaining: -1,
            ..Default::default()
        })));
        assert!(
            reader.read(&MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                current_consumed: 812,
                ..Default::default()
            }))
        );
        reader.read(&MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            fix_type: GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
            satellites_visible: 17,
            ..Default::default()
        }));
        reader.read(&MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
            ..Default::default()
        }));
        reader.read(&MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: -353_632_610,
            longitude: 1_491_652_300,
            altitude: 584_090,
            ..Default::default()
        }));
        reader.fill(&mut status);
        assert!((status.battery.voltage_v - 15.87).abs() < 1e-12);
        assert!((status.battery.current_a - 12.34).abs() < 1e-12);
        assert!(status.battery.remaining_pct.is_nan());
        assert_eq!(status.battery.consumed_mah, 812.0);
        assert_eq!((status.gps_fix, status.satellites), (GpsFix::RtkFixed, 17));
        assert_eq!(status.landed, LandedState::InAir);
        assert!(status.home.known && !status.ekf_origin.known);
        assert!((status.home.latitude_deg + 35.363261).abs() < 1e-9);
        assert!((status.home.altitude_amsl_m - 584.09).abs() < 1e-9);
        assert!(!reader.read(&MavMessage::HEARTBEAT(Default::default())));
    }
}
