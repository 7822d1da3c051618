//! The bridge's decisions by the clock: whether the link is alive and why not, when its health
//! is judged, which periodic sends are due, and which TIMESYNC answers are to our requests.
//! Time comes in as an argument.

use std::collections::VecDeque;

/// The link is alive while the autopilot's heartbeats keep coming.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkWatch {
    timeout_s: f64,
    last_heartbeat_ns: Option<u64>,
}

impl LinkWatch {
    pub fn new(timeout_s: f64) -> Self {
        Self {
            timeout_s,
            last_heartbeat_ns: None,
        }
    }

    pub fn heartbeat(&mut self, at_ns: u64) {
        self.last_heartbeat_ns = Some(at_ns);
    }

    pub fn alive(&self, now_ns: u64) -> bool {
        let timeout_ns = (self.timeout_s * 1e9) as u64;
        self.last_heartbeat_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= timeout_ns)
    }

    /// Why the link is down, or `None` while it is alive.
    pub fn down_because(&self, now_ns: u64) -> Option<String> {
        if self.alive(now_ns) {
            return None;
        }
        Some(match self.last_heartbeat_ns {
            None => "no heartbeat from the autopilot yet".to_owned(),
            Some(_) => format!(
                "no heartbeat from the autopilot for over {} s",
                self.timeout_s
            ),
        })
    }
}

/// How often the link's and the streams' health is judged (judging formats a reason).
const HEALTH_PERIOD_NS: u64 = 50_000_000;
/// The payload's status is sent this often, and at once when it changes.
const PAYLOAD_PERIOD_NS: u64 = 1_000_000_000;
/// Our heartbeat and TIMESYNC request, once a second as a GCS sends them.
const HEARTBEAT_PERIOD_NS: u64 = 1_000_000_000;

/// The periodic sends due in one pass.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Due {
    pub payload: bool,
    /// CAMERA_TRACKING_GEO_STATUS for the GCS (only while the link is alive).
    pub geo_status: bool,
    /// Our heartbeat; with a TIMESYNC request while the link is alive.
    pub heartbeat: bool,
}

/// When each periodic duty is next due; every one is due at the first pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// None: the geo status is not sent.
    geo_status_period_ns: Option<u64>,
    next_health_ns: u64,
    next_payload_ns: u64,
    next_geo_status_ns: u64,
    next_heartbeat_ns: u64,
}

impl Schedule {
    pub fn new(geo_status_rate_hz: f64) -> Self {
        Self {
            geo_status_period_ns: (geo_status_rate_hz > 0.0)
                .then(|| (1e9 / geo_status_rate_hz) as u64),
            next_health_ns: 0,
            next_payload_ns: 0,
            next_geo_status_ns: 0,
            next_heartbeat_ns: 0,
        }
    }

    /// Whether the health is to be judged now.
    pub fn health(&mut self, now_ns: u64) -> bool {
        due_every(&mut self.next_health_ns, now_ns, HEALTH_PERIOD_NS)
    }

    /// What to send now, given whether the payload's status changed since the last pass and
    /// whether the link is alive.
    pub fn sends(&mut self, now_ns: u64, payload_changed: bool, link_alive: bool) -> Due {
        let payload = due_every(&mut self.next_payload_ns, now_ns, PAYLOAD_PERIOD_NS);
        if payload_changed && !payload {
            self.next_payload_ns = now_ns + PAYLOAD_PERIOD_NS;
        }
        let geo_status = match self.geo_status_period_ns {
            Some(period) if link_alive => due_every(&mut self.next_geo_status_ns, now_ns, period),
            _ => false,
        };
        Due {
            payload: payload || payload_changed,
            geo_status,
            heartbeat: due_every(&mut self.next_heartbeat_ns, now_ns, HEARTBEAT_PERIOD_NS),
        }
    }
}

/// True when `next_ns` has come, and then the next one a period from now.
fn due_every(next_ns: &mut u64, now_ns: u64, period_ns: u64) -> bool {
    let due = now_ns >= *next_ns;
    if due {
        *next_ns = now_ns + period_ns;
    }
    due
}

/// Our latest TIMESYNC requests' times: an answer maps the autopilot's clock only when it is to
/// one of ours (a GCS on the same link makes its own round trips).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TimeRequests(VecDeque<u64>);

impl TimeRequests {
    /// Answers come within a few hundred milliseconds; older requests are forgotten.
    const KEPT: usize = 8;

    pub fn sent(&mut self, at_ns: u64) {
        if self.0.len() == Self::KEPT {
            self.0.pop_front();
        }
        self.0.push_back(at_ns);
    }

    pub fn ours(&self, sent_ns: u64) -> bool {
        self.0.contains(&sent_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn the_link_lives_from_a_heartbeat_until_the_timeout_and_says_why_it_is_down() {
        let mut link = LinkWatch::new(2.0);
        assert_eq!(
            link.down_because(0).as_deref(),
            Some("no heartbeat from the autopilot yet")
        );
        link.heartbeat(1_000 * MS);
        assert!(link.alive(3_000 * MS));
        assert_eq!(link.down_because(3_000 * MS), None);
        assert!(!link.alive(3_001 * MS));
        assert_eq!(
            link.down_because(3_001 * MS).as_deref(),
            Some("no heartbeat from the autopilot for over 2 s")
        );
        // A clock read before the heartbeat's stamp is not a silence.
        assert!(link.alive(500 * MS));
    }

    #[test]
    fn health_is_judged_every_50_ms() {
        let mut schedule = Schedule::new(0.0);
        let judged: Vec<u64> = (0..=200)
            .map(|ms| ms * MS)
            .filter(|&t| schedule.health(t))
            .collect();
        assert_eq!(judged, [0, 50 * MS, 100 * MS, 150 * MS, 200 * MS]);
    }

    /// The passes of 10 ms each over `ms` milliseconds at which `pick` is due.
    fn due_at(
        schedule: &mut Schedule,
        ms: u64,
        changed_at: &[u64],
        alive: impl Fn(u64) -> bool,
        pick: impl Fn(Due) -> bool,
    ) -> Vec<u64> {
        (0..=ms / 10)
            .map(|k| k * 10)
            .filter(|&t| pick(schedule.sends(t * MS, changed_at.contains(&t), alive(t))))
            .collect()
    }

    #[test]
    fn the_payload_is_sent_each_second_and_at_once_when_it_changes() {
        let mut schedule = Schedule::new(0.0);
        let sent = due_at(&mut schedule, 3_000, &[400, 410], |_| true, |d| d.payload);
        // A change restarts the second, so a burst of changes is not followed by a repeat.
        assert_eq!(sent, [0, 400, 410, 1_410, 2_410]);
    }

    #[test]
    fn the_geo_status_goes_at_its_rate_only_while_the_link_is_alive() {
        let mut schedule = Schedule::new(5.0);
        let sent = due_at(&mut schedule, 1_000, &[], |t| t < 500, |d| d.geo_status);
        assert_eq!(sent, [0, 200, 400]);
        let mut off = Schedule::new(0.0);
        assert!(due_at(&mut off, 1_000, &[], |_| true, |d| d.geo_status).is_empty());
    }

    #[test]
    fn our_heartbeat_goes_each_second_whether_or_not_the_link_is_alive() {
        let mut schedule = Schedule::new(0.0);
        let sent = due_at(&mut schedule, 2_500, &[], |_| false, |d| d.heartbeat);
        assert_eq!(sent, [0, 1_000, 2_000]);
    }

    #[test]
    fn only_the_latest_eight_requests_are_ours() {
        let mut requests = TimeRequests::default();
        for k in 1..=10 {
            requests.sent(k * 1_000);
        }
        assert!(!requests.ours(2_000));
        assert!(requests.ours(3_000) && requests.ours(10_000));
        assert!(!requests.ours(10_001));
    }
}
