//! The streams the bridge asks the autopilot for, and whether they come: each request's
//! COMMAND_ACK, and each stream's arrivals, good and rejected. A required stream that is
//! refused, unanswered, silent, entirely rejected or far below its rate is why the bridge is
//! `Degraded`.
//!
//! The ACK of MAV_CMD_SET_MESSAGE_INTERVAL names the command only, not the message, so the
//! requests go one at a time: the next is asked when the last is answered or given up.

use std::collections::VecDeque;

use mavlink::dialects::ardupilotmega::{
    MavCmd, ATTITUDE_DATA, BATTERY_STATUS_DATA, EXTENDED_SYS_STATE_DATA,
    GIMBAL_DEVICE_ATTITUDE_STATUS_DATA, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA,
    GPS_RAW_INT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, SYS_STATUS_DATA,
};
use mavlink::MessageData;
use serde::{Deserialize, Serialize};
use trackdrop_config::{require, Invalid};
use trackdrop_messages::CommandOutcome;

use crate::commands::CommandRequest;

/// A MAVLink message as the link budget and the logs see it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageKind {
    pub id: u32,
    pub name: &'static str,
    /// The payload's full length, extensions included (MAVLink 2 may cut trailing zeros).
    pub payload_bytes: usize,
}

impl MessageKind {
    pub const fn of<D: MessageData>() -> Self {
        Self {
            id: D::ID,
            name: D::NAME,
            payload_bytes: D::ENCODED_LEN,
        }
    }
}

/// How often to ask for each message, in Hz; 0 asks for none.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamRates {
    pub attitude_hz: f64,
    pub local_position_hz: f64,
    pub global_position_hz: f64,
    pub gimbal_attitude_hz: f64,
    pub sys_status_hz: f64,
    pub gps_raw_hz: f64,
    pub battery_hz: f64,
    pub extended_sys_state_hz: f64,
    pub home_position_hz: f64,
    pub gps_origin_hz: f64,
}

impl Default for StreamRates {
    fn default() -> Self {
        Self {
            attitude_hz: 50.0,
            local_position_hz: 50.0,
            global_position_hz: 50.0,
            gimbal_attitude_hz: 50.0,
            sys_status_hz: 1.0,
            gps_raw_hz: 1.0,
            battery_hz: 1.0,
            extended_sys_state_hz: 1.0,
            home_position_hz: 0.2,
            gps_origin_hz: 0.2,
        }
    }
}

/// One stream to ask for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stream {
    pub kind: MessageKind,
    pub rate_hz: f64,
    /// The pipeline cannot run without it: the geolocator and the gimbal need attitude,
    /// position and the gimbal's angles; the vehicle's status is for the operator.
    pub required: bool,
}

impl StreamRates {
    /// Every stream with a rate, required ones first.
    pub fn streams(&self) -> Vec<Stream> {
        self.table()
            .into_iter()
            .filter(|s| s.rate_hz > 0.0)
            .collect()
    }

    /// Every rate finite, non-negative and at most 400 Hz, and the pipeline's four asked for.
    pub fn validate(&self) -> Result<(), Invalid> {
        self.table().iter().try_for_each(|s| {
            require(
                (0.0..=400.0).contains(&s.rate_hz),
                s.kind.name,
                s.rate_hz,
                "Hz is outside 0..400",
            )?;
            require(
                !(s.required && s.rate_hz == 0.0),
                s.kind.name,
                s.rate_hz,
                "Hz: the pipeline needs this stream",
            )
        })
    }

    /// Every stream, those at 0 Hz included.
    fn table(&self) -> [Stream; 10] {
        let stream = |kind, rate_hz, required| Stream {
            kind,
            rate_hz,
            required,
        };
        [
            stream(MessageKind::of::<ATTITUDE_DATA>(), self.attitude_hz, true),
            stream(
                MessageKind::of::<LOCAL_POSITION_NED_DATA>(),
                self.local_position_hz,
                true,
            ),
            stream(
                MessageKind::of::<GLOBAL_POSITION_INT_DATA>(),
                self.global_position_hz,
                true,
            ),
            stream(
                MessageKind::of::<GIMBAL_DEVICE_ATTITUDE_STATUS_DATA>(),
                self.gimbal_attitude_hz,
                true,
            ),
            stream(
                MessageKind::of::<SYS_STATUS_DATA>(),
                self.sys_status_hz,
                false,
            ),
            stream(
                MessageKind::of::<GPS_RAW_INT_DATA>(),
                self.gps_raw_hz,
                false,
            ),
            stream(
                MessageKind::of::<BATTERY_STATUS_DATA>(),
                self.battery_hz,
                false,
            ),
            stream(
                MessageKind::of::<EXTENDED_SYS_STATE_DATA>(),
                self.extended_sys_state_hz,
                false,
            ),
            stream(
                MessageKind::of::<HOME_POSITION_DATA>(),
                self.home_position_hz,
                false,
            ),
            stream(
                MessageKind::of::<GPS_GLOBAL_ORIGIN_DATA>(),
                self.gps_origin_hz,
                false,
            ),
        ]
    }
}

/// What the autopilot answered to a stream's last request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Answer {
    NotAsked,
    Accepted,
    Refused(CommandOutcome),
    /// No ACK after every retry.
    Unanswered,
}

#[derive(Debug, Clone)]
struct Watched {
    stream: Stream,
    answer: Answer,
    answered_ns: u64,
    /// A request is out, waiting for its ACK; the last answer stands meanwhile.
    waiting: bool,
    /// Arrival times of good messages, and of rejected ones, within the window.
    good: VecDeque<u64>,
    rejected: VecDeque<u64>,
}

/// How a stream is judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchConfig {
    /// Arrivals are counted over this long (and at least three periods of the stream).
    pub window_ns: u64,
    /// A required stream below this fraction of its rate is not good enough.
    pub min_rate_fraction: f64,
    /// A refused or unanswered stream is asked again this long after.
    pub ask_again_ns: u64,
}

impl Default for WatchConfig {
    fn default() -> Self {
        Self {
            window_ns: 2_000_000_000,
            min_rate_fraction: 0.5,
            ask_again_ns: 5_000_000_000,
        }
    }
}

/// Every stream the bridge asked for, watched.
#[derive(Debug, Clone)]
pub struct StreamWatch {
    config: WatchConfig,
    streams: Vec<Watched>,
}

impl StreamWatch {
    pub fn new(streams: Vec<Stream>, config: WatchConfig) -> Self {
        let streams = streams
            .into_iter()
            .map(|stream| Watched {
                stream,
                answer: Answer::NotAsked,
                answered_ns: 0,
                waiting: false,
                good: VecDeque::new(),
                rejected: VecDeque::new(),
            })
            .collect();
        Self { config, streams }
    }

    /// The link is lost: an autopilot that comes back may have rebooted and forgotten them.
    pub fn reset(&mut self) {
        for s in &mut self.streams {
            s.answer = Answer::NotAsked;
            s.waiting = false;
            s.good.clear();
            s.rejected.clear();
        }
    }

    /// The next request to send, when none is waiting for its ACK: a stream not asked yet, or
    /// one refused or unanswered long enough ago to ask again.
    pub fn next_request(&mut self, now_ns: u64) -> Option<CommandRequest> {
        if self.streams.iter().any(|s| s.waiting) {
            return None;
        }
        let ask_again = self.config.ask_again_ns;
        let s = self.streams.iter_mut().find(|s| match s.answer {
            Answer::NotAsked => true,
            Answer::Refused(_) | Answer::Unanswered => {
                now_ns.saturating_sub(s.answered_ns) >= ask_again
            }
            Answer::Accepted => false,
        })?;
        s.waiting = true;
        let interval_us = 1e6 / s.stream.rate_hz;
        Some(CommandRequest {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            params: [
                s.stream.kind.id as f32,
                interval_us as f32,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            what: s.stream.kind.name,
        })
    }

    /// The request for the stream named `what` ended with `outcome`. Returns the stream, or
    /// `None` when `what` is not one of ours.
    pub fn answered(&mut self, what: &str, outcome: CommandOutcome, now_ns: u64) -> Option<Stream> {
        let s = self
            .streams
            .iter_mut()
            .find(|s| s.stream.kind.name == what && s.waiting)?;
        s.waiting = false;
        s.answer = match outcome {
            CommandOutcome::Accepted => Answer::Accepted,
            CommandOutcome::NoAnswer => Answer::Unanswered,
            refused => Answer::Refused(refused),
        };
        s.answered_ns = now_ns;
        Some(s.stream)
    }

    /// Whether the stream of message `id` is one the pipeline cannot run without, from now on
    /// (a follower that falls back to another source).
    pub fn set_required(&mut self, id: u32, required: bool) {
        for s in self.streams.iter_mut().filter(|s| s.stream.kind.id == id) {
            s.stream.required = required;
        }
    }

    /// A message with id `id` arrived; `good`: it became state (false: it was rejected).
    pub fn arrived(&mut self, id: u32, good: bool, now_ns: u64) {
        if let Some(s) = self.streams.iter_mut().find(|s| s.stream.kind.id == id) {
            match good {
                true => s.good.push_back(now_ns),
                false => s.rejected.push_back(now_ns),
            }
        }
    }

    /// Why the streams are not good enough for the pipeline, the first reason when several
    /// hold; `None` when every required stream comes as asked.
    pub fn verdict(&mut self, now_ns: u64) -> Option<String> {
        let config = self.config;
        self.streams.iter_mut().find_map(|s| {
            let window = config.window_ns.max((3e9 / s.stream.rate_hz) as u64);
            let since = now_ns.saturating_sub(window);
            for arrivals in [&mut s.good, &mut s.rejected] {
                while arrivals.front().is_some_and(|&t| t < since) {
                    arrivals.pop_front();
                }
            }
            if !s.stream.required {
                return None;
            }
            let name = s.stream.kind.name;
            match s.answer {
                Answer::Refused(result) => {
                    return Some(format!("autopilot refused the {name} stream: {result:?}"))
                }
                Answer::Unanswered => return Some(format!("no ACK to the {name} stream request")),
                Answer::NotAsked => return None,
                Answer::Accepted => {}
            }
            // A full window after the autopilot agreed, the stream must be there.
            if now_ns.saturating_sub(s.answered_ns) < window {
                return None;
            }
            let seconds = window as f64 * 1e-9;
            if s.good.is_empty() && !s.rejected.is_empty() {
                return Some(format!("every {name} is rejected"));
            }
            if s.good.is_empty() {
                return Some(format!("no {name} for {seconds:.0} s"));
            }
            let rate_hz = s.good.len() as f64 / seconds;
            (rate_hz < config.min_rate_fraction * s.stream.rate_hz).then(|| {
                format!(
                    "{name} below {:.0}% of its {} Hz",
                    config.min_rate_fraction * 100.0,
                    s.stream.rate_hz
                )
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000_000_000;

    fn watch() -> StreamWatch {
        StreamWatch::new(StreamRates::default().streams(), WatchConfig::default())
    }

    /// Answers every request with `answer(name)`, as an autopilot would one by one.
    fn ask_all(watch: &mut StreamWatch, now: u64, answer: impl Fn(&str) -> CommandOutcome) {
        while let Some(request) = watch.next_request(now) {
            assert_eq!(request.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
            assert!(
                watch.next_request(now).is_none(),
                "one request waits at a time"
            );
            watch.answered(request.what, answer(request.what), now);
        }
    }

    fn feed(watch: &mut StreamWatch, id: u32, hz: u64, good: bool, from: u64, to: u64) {
        let mut t = from;
        while t < to {
            watch.arrived(id, good, t);
            t += S / hz;
        }
    }

    #[test]
    fn the_request_asks_for_the_message_at_its_interval_in_microseconds() {
        let mut w = watch();
        let first = w.next_request(0).unwrap();
        assert_eq!(first.what, "ATTITUDE");
        assert_eq!(first.params[0], 30.0);
        assert_eq!(first.params[1], 20_000.0);
    }

    #[test]
    fn streams_that_come_as_asked_give_no_reason() {
        let mut w = watch();
        ask_all(&mut w, 0, |_| CommandOutcome::Accepted);
        for id in [30, 32, 33, 285] {
            feed(&mut w, id, 50, true, 0, 3 * S);
        }
        assert_eq!(w.verdict(3 * S), None);
    }

    #[test]
    fn a_refused_required_stream_is_a_reason_and_is_asked_again_later() {
        let mut w = watch();
        ask_all(&mut w, 0, |name| match name {
            "GIMBAL_DEVICE_ATTITUDE_STATUS" => CommandOutcome::Denied,
            _ => CommandOutcome::Accepted,
        });
        assert_eq!(
            w.verdict(MS).as_deref(),
            Some("autopilot refused the GIMBAL_DEVICE_ATTITUDE_STATUS stream: Denied")
        );
        assert!(w.next_request(4 * S).is_none());
        assert_eq!(
            w.next_request(5 * S).map(|r| r.what),
            Some("GIMBAL_DEVICE_ATTITUDE_STATUS")
        );
        assert!(
            w.verdict(5 * S).is_some(),
            "the refusal stands while the request is out again"
        );
    }

    #[test]
    fn a_refused_status_stream_is_no_reason() {
        let mut w = watch();
        ask_all(&mut w, 0, |name| match name {
            "EXTENDED_SYS_STATE" => CommandOutcome::Unsupported,
            _ => CommandOutcome::Accepted,
        });
        for id in [30, 32, 33, 285] {
            feed(&mut w, id, 50, true, 0, 3 * S);
        }
        assert_eq!(w.verdict(3 * S), None);
    }

    #[test]
    fn an_unanswered_request_is_a_reason() {
        let mut w = watch();
        let first = w.next_request(0).unwrap();
        w.answered(first.what, CommandOutcome::NoAnswer, S);
        assert_eq!(
            w.verdict(S).as_deref(),
            Some("no ACK to the ATTITUDE stream request")
        );
    }

    #[test]
    fn a_silent_a_rejected_and_a_thin_stream_are_told_apart() {
        let mut w = watch();
        ask_all(&mut w, 0, |_| CommandOutcome::Accepted);
        // Within the first window nothing is judged.
        assert_eq!(w.verdict(S), None);
        feed(&mut w, 30, 50, true, 0, 10 * S);
        feed(&mut w, 32, 50, true, 0, 10 * S);
        feed(&mut w, 33, 50, true, 0, 10 * S);
        assert_eq!(
            w.verdict(10 * S).as_deref(),
            Some("no GIMBAL_DEVICE_ATTITUDE_STATUS for 2 s")
        );
        feed(&mut w, 285, 50, false, 8 * S, 10 * S);
        assert_eq!(
            w.verdict(10 * S).as_deref(),
            Some("every GIMBAL_DEVICE_ATTITUDE_STATUS is rejected")
        );
        feed(&mut w, 285, 10, true, 10 * S, 12 * S);
        assert_eq!(
            w.verdict(12 * S).as_deref(),
            Some("no ATTITUDE for 2 s"),
            "the others stopped at 10 s"
        );
        for id in [30, 32, 33] {
            feed(&mut w, id, 50, true, 10 * S, 12 * S);
        }
        assert_eq!(
            w.verdict(12 * S).as_deref(),
            Some("GIMBAL_DEVICE_ATTITUDE_STATUS below 50% of its 50 Hz")
        );
    }

    #[test]
    fn a_lost_link_asks_for_everything_again() {
        let mut w = watch();
        ask_all(&mut w, 0, |_| CommandOutcome::Accepted);
        assert!(w.next_request(S).is_none());
        w.reset();
        assert_eq!(w.next_request(S).map(|r| r.what), Some("ATTITUDE"));
    }

    #[test]
    fn rates_are_checked() {
        assert!(StreamRates::default().validate().is_ok());
        let none = StreamRates {
            gimbal_attitude_hz: 0.0,
            ..Default::default()
        };
        assert!(none
            .validate()
            .unwrap_err()
            .to_string()
            .contains("the pipeline needs this stream"));
        let quiet = StreamRates {
            battery_hz: 0.0,
            ..Default::default()
        };
        assert!(quiet.validate().is_ok());
        assert_eq!(
            quiet.streams().len(),
            StreamRates::default().streams().len() - 1
        );
        let wild = StreamRates {
            attitude_hz: f64::NAN,
            ..Default::default()
        };
        assert!(wild.validate().is_err());
    }
}
