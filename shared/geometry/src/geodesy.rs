//! Local NED at a home point <-> WGS84, through the map_3d crate (no ellipsoid maths here).

use map_3d::Ellipsoid;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A WGS84 position, degrees and metres above the ellipsoid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wgs84 {
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    pub altitude_m: f64,
}

/// The origin of the local NED frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Home(pub Wgs84);

impl Home {
    pub fn to_wgs84(&self, point_ned_m: &Vector3<f64>) -> Wgs84 {
        let (lat, lon, alt) = map_3d::ned2geodetic(
            point_ned_m.x,
            point_ned_m.y,
            point_ned_m.z,
            self.0.latitude_deg.to_radians(),
            self.0.longitude_deg.to_radians(),
            self.0.altitude_m,
            Ellipsoid::WGS84,
        );
        Wgs84 {
            latitude_deg: lat.to_degrees(),
            longitude_deg: lon.to_degrees(),
            altitude_m: alt,
        }
    }

    pub fn to_ned(&self, position: &Wgs84) -> Vector3<f64> {
        let (n, e, d) = map_3d::geodetic2ned(
            position.latitude_deg.to_radians(),
            position.longitude_deg.to_radians(),
            position.altitude_m,
            self.0.latitude_deg.to_radians(),
            self.0.longitude_deg.to_radians(),
            self.0.altitude_m,
            Ellipsoid::WGS84,
        );
        Vector3::new(n, e, d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ned_round_trips_through_wgs84_within_a_millimetre() {
        let home = Home(Wgs84 {
            latitude_deg: 47.397742,
            longitude_deg: 8.545594,
            altitude_m: 488.0,
        });
        for p in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1500.0, -820.0, 80.0),
            Vector3::new(-3.0, 12.0, -120.0),
        ] {
            let back = home.to_ned(&home.to_wgs84(&p));
            assert!((back - p).norm() < 1e-3, "{p} -> {back}");
        }
    }

    #[test]
    fn a_kilometre_north_is_about_a_hundredth_of_a_degree() {
        // Meridian arc at 47.4 deg on WGS84: about 111.2 km per degree.
        let home = Home(Wgs84 {
            latitude_deg: 47.4,
            longitude_deg: 8.5,
            altitude_m: 0.0,
        });
        let north = home.to_wgs84(&Vector3::new(1000.0, 0.0, 0.0));
        assert!(
            (north.latitude_deg - 47.4 - 1000.0 / 111_200.0).abs() < 2e-5,
            "{north:?}"
        );
    }
}
