//! What the dashboard shows, folded from the vehicle's messages as they arrive; pure, so it is
//! tested without a bus or a browser. Serialised as the JSON the page draws.

use std::collections::VecDeque;

use serde::Serialize;
use trackdrop_messages::{
    CameraThumbnail, GimbalState, Health, PayloadPhase, PayloadState, PayloadStatus, ReleasePlan,
    ServiceEvent, SimTruth, TrackStatus, Tracks, UavState, VehicleStatus,
};

/// Points kept per drawn track (at `TRAIL_PERIOD_NS`, five minutes).
const TRAIL_POINTS: usize = 1500;
const TRAIL_PERIOD_NS: u64 = 200_000_000;
const EVENTS: usize = 12;

#[derive(Debug, Clone, Default, Serialize)]
pub struct Trail {
    points: VecDeque<[f64; 2]>,
    #[serde(skip)]
    last_ns: u64,
}

impl Trail {
    fn push(&mut self, stamp_ns: u64, [n, e]: [f64; 2]) {
        if stamp_ns < self.last_ns + TRAIL_PERIOD_NS && !self.points.is_empty() {
            return;
        }
        self.last_ns = stamp_ns;
        if self.points.len() == TRAIL_POINTS {
            self.points.pop_front();
        }
        self.points.push_back([n, e]);
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Uav {
    pub ned_m: [f64; 3],
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    pub altitude_amsl_m: f64,
    pub ground_speed_m_s: f64,
    pub heading_deg: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Target {
    pub id: u32,
    pub status: TrackStatus,
    pub ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    /// Horizontal covariance (nn, ne, ee), m^2, for the ellipse.
    pub cov_m2: [f64; 3],
    pub hits: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    pub state: String,
    pub refusal: String,
    pub track_id: u32,
    pub predicted_impact_ned_m: [f64; 3],
    pub predicted_miss_m: f64,
    pub predicted_cep_m: f64,
    pub time_to_release_s: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Service {
    pub name: String,
    pub state: String,
    pub reported: String,
    pub pid: u32,
    pub restarts: u32,
    pub rejected: u64,
    /// Why the service reports itself degraded.
    pub reason: String,
}

/// What the autopilot says of the vehicle.
#[derive(Debug, Clone, Serialize)]
pub struct Vehicle {
    pub armed: bool,
    pub mode: String,
    pub landed: String,
    pub gps: String,
    pub battery: String,
}

/// The payload's release, with its times since the release command (ms).
#[derive(Debug, Clone, Serialize)]
pub struct Payload {
    pub state: String,
    pub outcome: String,
    pub answered_after_ms: Option<f64>,
    pub released_after_ms: Option<f64>,
}

/// The simulator's truth, shown in SIL only.
#[derive(Debug, Clone, Serialize)]
pub struct Truth {
    pub target_ned_m: [f64; 3],
    pub impact_ned_m: Option<[f64; 3]>,
    pub miss_m: Option<f64>,
}

/// The station's Zenoh session to the vehicle.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum Link {
    #[default]
    Connecting,
    /// The last attempt failed; the station keeps trying.
    Unreachable {
        error: String,
    },
    Connected,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct Snapshot {
    pub vehicle: String,
    /// The endpoints the station dials.
    pub endpoints: String,
    pub link: Link,
    /// Stack time of the newest message (ns), 0 before any.
    pub latest_ns: u64,
    pub uav: Option<Uav>,
    pub uav_trail: Trail,
    pub gimbal_deg: Option<[f64; 2]>,
    pub target: Option<Target>,
    pub target_trail: Trail,
    pub plan: Option<Plan>,
    pub vehicle_status: Option<Vehicle>,
    pub payload: Option<Payload>,
    pub services: Vec<Service>,
    pub events: VecDeque<String>,
    pub truth: Option<Truth>,
    /// What the operator last did from this station, and what came of it.
    pub operator: Option<String>,
    /// Capture time of the newest camera thumbnail (0: none yet); the page fetches the JPEG.
    pub thumbnail_ns: u64,
    #[serde(skip)]
    pub thumbnail_jpeg: std::sync::Arc<Vec<u8>>,
}

fn name<T: std::fmt::Debug>(value: T) -> String {
    format!("{value:?}")
}

impl Snapshot {
    pub fn new(vehicle: &str, endpoints: &str) -> Self {
        Self {
            vehicle: vehicle.to_owned(),
            endpoints: endpoints.to_owned(),
            ..Default::default()
        }
    }

    fn seen(&mut self, stamp_ns: u64) {
        self.latest_ns = self.latest_ns.max(stamp_ns);
    }

    pub fn uav(&mut self, s: &UavState) {
        self.seen(s.header.stamp_ns);
        let [n, e, _] = s.position_ned_m;
        let [vn, ve, _] = s.velocity_ned_m_s;
        let [w, x, y, z] = s.ned_from_body_wxyz;
        let heading = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        self.uav_trail.push(s.header.stamp_ns, [n, e]);
        self.uav = Some(Uav {
            ned_m: s.position_ned_m,
            latitude_deg: s.latitude_deg,
            longitude_deg: s.longitude_deg,
            altitude_amsl_m: s.altitude_amsl_m,
            ground_speed_m_s: vn.hypot(ve),
            heading_deg: heading.to_degrees(),
        });
    }

    pub fn gimbal(&mut self, g: &GimbalState) {
        self.seen(g.header.stamp_ns);
        self.gimbal_deg = Some([g.yaw_rad.to_degrees(), g.tilt_rad.to_degrees()]);
    }

    pub fn tracks(&mut self, t: &Tracks) {
        self.seen(t.header.stamp_ns);
        self.target = t.primary().map(|p| {
            let [n, e, _] = p.position_ned_m;
            self.target_trail.push(t.header.stamp_ns, [n, e]);
            let c = p.position_cov_m2;
            Target {
                id: p.id,
                status: p.status,
                ned_m: p.position_ned_m,
                velocity_ned_m_s: p.velocity_ned_m_s,
                cov_m2: [c[0], c[1], c[4]],
                hits: p.hits,
            }
        });
    }

    pub fn plan(&mut self, p: &ReleasePlan) {
        self.seen(p.header.stamp_ns);
        self.plan = Some(Plan {
            state: name(p.state),
            refusal: name(p.refusal),
            track_id: p.track_id,
            predicted_impact_ned_m: p.predicted_impact_ned_m,
            predicted_miss_m: p.predicted_miss_m,
            predicted_cep_m: p.predicted_cep_m,
            time_to_release_s: p.time_to_release_s,
        });
    }

    pub fn vehicle_status(&mut self, v: &VehicleStatus) {
        self.seen(v.header.stamp_ns);
        let b = v.battery;
        let battery = match (b.voltage_v.is_finite(), b.remaining_pct.is_finite()) {
            (true, true) => format!("{:.1} V, {:.0}%", b.voltage_v, b.remaining_pct),
            (true, false) => format!("{:.1} V", b.voltage_v),
            _ => "-".to_owned(),
        };
        let gps = match v.satellites {
            u8::MAX => name(v.gps_fix),
            n => format!("{:?}, {n} satellites", v.gps_fix),
        };
        self.vehicle_status = Some(Vehicle {
            armed: v.armed,
            mode: v.mode.as_str().to_owned(),
            landed: name(v.landed),
            gps,
            battery,
        });
    }

    pub fn payload(&mut self, p: &PayloadStatus) {
        self.seen(p.header.stamp_ns);
        let after = |ns: u64| {
            (ns > 0 && p.requested_ns > 0).then(|| ns.saturating_sub(p.requested_ns) as f64 * 1e-6)
        };
        self.payload = Some(Payload {
            state: name(p.state),
            outcome: match p.state {
                PayloadState::Held => String::new(),
                _ => name(p.outcome),
            },
            answered_after_ms: after(p.answered_ns),
            released_after_ms: after(p.released_ns),
        });
    }

    pub fn health(&mut self, h: &Health) {
        self.seen(h.header.stamp_ns);
        self.services = h
            .services
            .iter()
            .map(|s| Service {
                name: s.name.as_str().to_owned(),
                state: name(s.state),
                reported: name(s.reported),
                pid: s.pid,
                restarts: s.restarts,
                rejected: s.counters.rejected,
                reason: s.reason.as_str().to_owned(),
            })
            .collect();
    }

    pub fn event(&mut self, e: &ServiceEvent) {
        self.seen(e.header.stamp_ns);
        if self.events.len() == EVENTS {
            self.events.pop_front();
        }
        self.events.push_back(format!(
            "{} {:?} {}",
            e.service.as_str(),
            e.kind,
            e.detail.as_str()
        ));
    }

    pub fn thumbnail(&mut self, t: &CameraThumbnail) {
        self.thumbnail_ns = t.header.stamp_ns;
        self.thumbnail_jpeg = std::sync::Arc::new(t.jpeg.iter().copied().collect());
    }

    pub fn truth(&mut self, t: &SimTruth) {
        let landed = t.payload == PayloadPhase::Landed;
        self.truth = Some(Truth {
            target_ned_m: t.target_ned_m,
            impact_ned_m: landed.then_some(t.payload_ned_m),
            miss_m: landed.then_some(t.miss_m),
        });
    }
}

#[cfg(test)]
mod tests {
    use trackdrop_messages::{Header, PlannerState, RefusalReason, Track};

    use super::*;

    fn header(stamp_ns: u64) -> Header {
        Header {
            stamp_ns,
            ..Default::default()
        }
    }

    #[test]
    fn messages_fold_into_what_the_page_draws() {
        let mut s = Snapshot::new("uav1", "tcp/127.0.0.1:7447");
        // Heading 90 degrees: a quarter turn about down.
        let half = std::f64::consts::FRAC_PI_4;
        for k in 0..20u64 {
            s.uav(&UavState {
                header: header(k * 50_000_000),
                position_ned_m: [k as f64, 2.0, -20.0],
                velocity_ned_m_s: [3.0, 4.0, 0.0],
                ned_from_body_wxyz: [half.cos(), 0.0, 0.0, half.sin()],
                ..Default::default()
            });
        }
        let uav = s.uav.clone().unwrap();
        assert_eq!(uav.ground_speed_m_s, 5.0);
        assert!((uav.heading_deg - 90.0).abs() < 1e-9);
        // 20 states over 0.95 s, a trail point every 0.2 s.
        assert_eq!(s.uav_trail.points.len(), 5);

        let mut tracks = Tracks {
            header: header(2_000_000_000),
            primary_id: 4,
            has_primary: true,
            ..Default::default()
        };
        tracks
            .tracks
            .push(Track {
                id: 4,
                status: TrackStatus::Confirmed,
                position_ned_m: [30.0, 1.0, 0.0],
                position_cov_m2: [0.5, 0.1, 0.0, 0.1, 0.3, 0.0, 0.0, 0.0, 9.0],
                ..Default::default()
            })
            .unwrap();
        s.tracks(&tracks);
        assert_eq!(s.target.as_ref().unwrap().cov_m2, [0.5, 0.1, 0.3]);
        s.plan(&ReleasePlan {
            header: header(2_100_000_000),
            state: PlannerState::Refused,
            refusal: RefusalReason::NotAuthorized,
            ..Default::default()
        });
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["plan"]["refusal"], "NotAuthorized");
        assert_eq!(json["target"]["status"], "Confirmed");
        assert_eq!(json["latest_ns"], 2_100_000_000u64);
        assert_eq!(
            json["uav_trail"]["points"][1],
            serde_json::json!([4.0, 2.0])
        );
        tracks.has_primary = false;
        s.tracks(&tracks);
        assert!(s.target.is_none(), "no primary, no target drawn");
    }
}
