//! The autopilot stamps its messages with its boot time (`time_boot_ms`); the stack needs them
//! on the companion's monotonic clock, so that exposure-time interpolation of attitude and
//! gimbal angles uses one time base. The mapping is an offset that drifts: two crystals differ
//! by up to 0.1%, a millisecond a second.
//!
//! Each second contributes its best sample: without TIMESYNC, the smallest `arrival - boot`
//! (the least delayed message bounds the offset from above by its transport latency, and
//! jitter can only make a sample larger); with TIMESYNC round trips, the offset of the one
//! with the shortest round trip (`sent - autopilot time`: both autopilots stamp a request as
//! it comes in, ArduPilot with its receive time, `GCS_MAVLINK::timesync_receive_timestamp_ns`
//! in `GCS_Common.cpp`, PX4 as it handles it, `MavlinkTimesync::handle_message` in
//! `mavlink_timesync.cpp`, and the answer then waits for a send slot: ArduPilot SITL's came
//! back 4-5 ms later than a round trip's midpoint would have it, so the request's departure,
//! early by the uplink only, is what pairs with the stamp).
//! A line through the last seconds' samples follows the drift either way; no stamp is ever
//! put before the message could have been sent. A boot time that jumps back means the
//! autopilot rebooted: start again.

use std::collections::VecDeque;

/// One second's best sample: at autopilot time `boot_ns`, companion time = boot + `offset_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    /// Companion time of the second it belongs to.
    second_ns: u64,
    boot_ns: i64,
    offset_ns: i64,
    /// Its quality: the latency bound (one-way) or the round trip; smaller is better.
    spread_ns: u64,
}

/// How the offset is learned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// From when messages arrive.
    Arrivals,
    /// From TIMESYNC round trips, once the autopilot answers one.
    RoundTrips,
}

pub struct BootClock {
    block_ns: u64,
    max_blocks: usize,
    /// Completed seconds, oldest first, then the current one.
    samples: VecDeque<Sample>,
    source: Source,
    /// The smallest `arrival - boot` of the current second: no stamp goes past it.
    bound: Option<(u64, i64)>,
    last_boot_ns: Option<u64>,
}

/// A second per sample, twenty of them: enough to see a 0.1% drift through a few milliseconds
/// of jitter, short enough to follow a drift that changes with temperature.
const BLOCK_NS: u64 = 1_000_000_000;
const MAX_BLOCKS: usize = 20;

impl Default for BootClock {
    fn default() -> Self {
        Self::new(BLOCK_NS, MAX_BLOCKS)
    }
}

impl BootClock {
    pub fn new(block_ns: u64, max_blocks: usize) -> Self {
        Self {
            block_ns,
            max_blocks: max_blocks.max(1),
            samples: VecDeque::new(),
            source: Source::Arrivals,
            bound: None,
            last_boot_ns: None,
        }
    }

    pub fn source(&self) -> Source {
        self.source
    }

    /// A boot time more than a second back: the autopilot rebooted.
    fn rebooted(&mut self, boot_ns: u64) {
        if self
            .last_boot_ns
            .is_some_and(|last| boot_ns + 1_000_000_000 < last)
        {
            self.samples.clear();
            self.bound = None;
            self.source = Source::Arrivals;
            self.last_boot_ns = None;
        }
        self.last_boot_ns = Some(self.last_boot_ns.map_or(boot_ns, |l| l.max(boot_ns)));
    }

    /// Keeps `sample` if it is its second's best.
    fn learn(&mut self, sample: Sample) {
        let second = sample.second_ns / self.block_ns;
        match self.samples.back_mut() {
            Some(last) if last.second_ns / self.block_ns == second => {
                if sample.spread_ns < last.spread_ns
                    || (sample.spread_ns == last.spread_ns && sample.offset_ns < last.offset_ns)
                {
                    *last = sample;
                }
            }
            _ => {
                self.samples.push_back(sample);
                if self.samples.len() > self.max_blocks {
                    self.samples.pop_front();
                }
            }
        }
    }

    /// The offset at autopilot time `boot_ns`: the least-squares line through the completed
    /// seconds' samples (the current second's best so far may not be good yet), or the
    /// current one alone at the start.
    fn offset_at(&self, boot_ns: i64) -> Option<f64> {
        let completed = self.samples.len().saturating_sub(1).max(1);
        let samples = || self.samples.iter().take(completed);
        let last = self.samples.get(completed - 1)?;
        let n = completed as f64;
        // Centred on the newest sample, so that f64 keeps nanoseconds.
        let points = samples().map(|s| ((s.boot_ns - last.boot_ns) as f64, s.offset_ns as f64));
        let (sx, sy) = points
            .clone()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
        let (mx, my) = (sx / n, sy / n);
        let (sxx, sxy) = points.fold((0.0, 0.0), |(a, b), (x, y)| {
            (a + (x - mx) * (x - mx), b + (x - mx) * (y - my))
        });
        // A second of spread at least before a slope is trusted.
        let slope = if sxx > 1e18 { sxy / sxx } else { 0.0 };
        Some(my + slope * ((boot_ns - last.boot_ns) as f64 - mx))
    }

    /// Learns from a message stamped `boot_ms` that arrived at `arrival_ns` (companion clock),
    /// and returns its stamp on the companion clock.
    pub fn stamp(&mut self, boot_ms: u32, arrival_ns: u64) -> u64 {
        let boot_ns = u64::from(boot_ms) * 1_000_000;
        self.rebooted(boot_ns);
        let offset = arrival_ns as i64 - boot_ns as i64;
        let second = arrival_ns / self.block_ns;
        self.bound = match self.bound {
            Some((s, o)) if s == second => Some((s, o.min(offset))),
            _ => Some((second, offset)),
        };
        if self.source == Source::Arrivals {
            self.learn(Sample {
                second_ns: arrival_ns,
                boot_ns: boot_ns as i64,
                offset_ns: offset,
                // The offset itself is the bound: the smaller, the less latency in it.
                spread_ns: offset.max(0) as u64,
            });
        }
        let estimate = self
            .offset_at(boot_ns as i64)
            .map_or(offset, |o| o.round() as i64);
        let bound = self.bound.map_or(offset, |(_, o)| o);
        (boot_ns as i64 + estimate.min(bound)).max(0) as u64
    }

    /// A TIMESYNC answer: our request went out at `sent_ns`, the autopilot's clock read
    /// `autopilot_ns` (since its boot) when the request came in, and the answer came back at
    /// `received_ns`. From now on round trips set the offset. An answer that would put
    /// messages' stamps after their arrival (another unit, another clock) is refused.
    pub fn round_trip(
        &mut self,
        sent_ns: u64,
        autopilot_ns: u64,
        received_ns: u64,
    ) -> Result<(), RoundTripRefused> {
        if received_ns < sent_ns {
            return Err(RoundTripRefused::BeforeItWasSent);
        }
        let offset = sent_ns as i64 - autopilot_ns as i64;
        // time_boot_ms truncates up to a millisecond; allow that and a little.
        let slack = 2_000_000;
        if let Some((_, bound)) = self.bound {
            if offset > bound + slack {
                return Err(RoundTripRefused::AfterArrivals {
                    by_ms: (offset - bound) / 1_000_000,
                });
            }
        }
        self.rebooted(autopilot_ns);
        if self.source == Source::Arrivals {
            self.samples.clear();
            self.source = Source::RoundTrips;
        }
        self.learn(Sample {
            second_ns: received_ns,
            boot_ns: autopilot_ns as i64,
            offset_ns: offset,
            spread_ns: received_ns - sent_ns,
        });
        Ok(())
    }
}

/// Why a TIMESYNC answer was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RoundTripRefused {
    #[error("a TIMESYNC answer received before its request was sent")]
    BeforeItWasSent,
    #[error("a TIMESYNC answer that would stamp messages {by_ms} ms after they arrived")]
    AfterArrivals { by_ms: i64 },
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000_000_000;

    /// A deterministic jitter in 0..`max_ns` (a Weyl sequence).
    fn jitter(k: u64, max_ns: u64) -> u64 {
        (k.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 11) % max_ns
    }

    /// The autopilot's clock reads `boot(t)` at companion time `t`, for a clock `ppm` fast.
    fn boot_at(t_ns: u64, start_ns: u64, ppm: i64) -> u64 {
        let elapsed = (t_ns - start_ns) as i128;
        (elapsed + elapsed * i128::from(ppm) / 1_000_000) as u64
    }

    /// Worst stamp error over ten minutes of 50 Hz messages (and, with `timesync`, a round
    /// trip a second), after the first 30 s.
    fn worst_error_ms(ppm: i64, floor_ns: u64, timesync: bool) -> f64 {
        let mut clock = BootClock::default();
        let start = 7 * S;
        let mut worst = 0u64;
        for k in 0..(600 * 50) {
            let taken = start + k * 20 * MS;
            let boot = boot_at(taken, start, ppm);
            let boot_ms = (boot / MS) as u32;
            // The stamp's truth: when the autopilot's clock read boot_ms, on ours.
            let truth = start
                + ((boot_ms as u64 * MS) as i128 * 1_000_000 / (1_000_000 + i128::from(ppm)))
                    as u64;
            let arrival = taken + floor_ns + jitter(k, 8 * MS);
            let stamp = clock.stamp(boot_ms, arrival);
            if timesync && k % 50 == 25 {
                // As the autopilots answer: the request stamped as it comes in (a short
                // uplink), the answer held for a send slot of up to 10 ms, then the downlink.
                let sent = taken;
                let there = sent + 300_000 + jitter(k + 1, MS);
                let back = there + jitter(k + 2, 10 * MS) + floor_ns;
                clock
                    .round_trip(sent, boot_at(there, start, ppm), back)
                    .unwrap();
            }
            if k > 30 * 50 {
                worst = worst.max(stamp.abs_diff(truth));
            }
        }
        worst as f64 / MS as f64
    }

    #[test]
    fn arrivals_follow_a_clock_that_drifts_either_way() {
        // 0.1% fast and slow, a 1 ms floor latency and 8 ms of jitter: within 2 ms after ten
        // minutes (a fixed offset would be off by 600 ms by then).
        for ppm in [1_000, -1_000, 0] {
            let worst = worst_error_ms(ppm, MS, false);
            assert!(worst < 2.0, "{ppm} ppm: {worst} ms");
        }
    }

    #[test]
    fn round_trips_take_the_latency_out() {
        // A 15 ms floor latency (a slow radio) is in every one-way stamp; TIMESYNC's round
        // trips cancel it, drift or not.
        for ppm in [1_000, -1_000] {
            let one_way = worst_error_ms(ppm, 15 * MS, false);
            assert!(one_way > 15.0, "{one_way}");
            let worst = worst_error_ms(ppm, 15 * MS, true);
            assert!(worst < 2.0, "{ppm} ppm: {worst} ms");
        }
    }

    #[test]
    fn the_least_delayed_message_sets_the_offset() {
        let mut clock = BootClock::default();
        let start = 5 * S;
        // Latencies of 10 ms plus up to 8 ms of jitter, no drift.
        let mut worst = 0i64;
        for k in 0..500u64 {
            let boot_ms = (k * 20) as u32;
            let latency = 10 * MS + (k * 7_919 % 8) * MS;
            let stamp = clock.stamp(boot_ms, start + u64::from(boot_ms) * MS + latency);
            let truth = start + u64::from(boot_ms) * MS;
            if k > 60 {
                worst = worst.max((stamp as i64 - truth as i64).abs());
            }
        }
        // Once a minimum-latency message was seen, stamps are off by that latency only.
        assert_eq!(worst, 10 * MS as i64);
    }

    #[test]
    fn an_answer_held_for_a_send_slot_does_not_skew_the_clock() {
        // The autopilot's clock reads 0 at companion time 1 s; every request comes in 0.3 ms
        // after it was sent and its answer waits 9 ms for a send slot (ArduPilot SITL: 4-5 ms
        // past the round trip's midpoint). A message stamped `b` arrives 2 ms after it.
        let mut clock = BootClock::default();
        let offset = S;
        for second in 1..30u64 {
            let sent = offset + second * S;
            let autopilot_ns = sent + 300_000 - offset;
            clock
                .round_trip(sent, autopilot_ns, sent + 10 * MS)
                .unwrap();
            let boot_ms = (second * 1_000 + 500) as u32;
            let arrival = offset + u64::from(boot_ms) * MS + 2 * MS;
            let stamp = clock.stamp(boot_ms, arrival);
            let truth = offset + u64::from(boot_ms) * MS;
            // Early by the uplink only (the midpoint would put it 4.7 ms late).
            assert!(
                stamp.abs_diff(truth) <= 300_000,
                "{} ns off",
                stamp.abs_diff(truth)
            );
        }
    }

    #[test]
    fn an_answer_in_another_unit_is_refused() {
        let mut clock = BootClock::default();
        clock.stamp(10_000, 10_005 * MS);
        // Microseconds where nanoseconds belong: the offset would be ~10 s late.
        assert_eq!(
            clock.round_trip(10_100 * MS, 10_050_000, 10_102 * MS),
            Err(RoundTripRefused::AfterArrivals { by_ms: 10_084 })
        );
        assert_eq!(clock.source(), Source::Arrivals);
        assert!(clock
            .round_trip(10_100 * MS, 10_097 * MS, 10_102 * MS)
            .is_ok());
        assert_eq!(clock.source(), Source::RoundTrips);
    }

    #[test]
    fn a_reboot_starts_over() {
        let mut clock = BootClock::default();
        clock.stamp(600_000, 700 * S);
        // Rebooted: boot time back near zero, at a later arrival time.
        let stamp = clock.stamp(1_000, 800 * S);
        assert_eq!(stamp, 800 * S);
    }

    #[test]
    fn no_stamp_is_before_the_message_could_have_been_sent() {
        let mut clock = BootClock::default();
        for k in 0..100u32 {
            clock.stamp(k * 20, u64::from(k) * 20 * MS + 50 * MS);
        }
        // The link got faster (50 ms to 1 ms): the new message bounds the stamp at once.
        let stamp = clock.stamp(2_000, 2_001 * MS);
        assert_eq!(stamp, 2_001 * MS);
    }
}
