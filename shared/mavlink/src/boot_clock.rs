//! The autopilot stamps its messages with its boot time (`time_boot_ms`); the stack needs them
//! on the companion's monotonic clock, so that exposure-time interpolation of attitude and
//! gimbal angles uses one time base. Without TIMESYNC, the offset is the smallest
//! `arrival - boot` seen over a sliding window: the least delayed message bounds the offset
//! from above by its transport latency, and jitter can only make a sample larger, never
//! smaller. A boot time that jumps back means the autopilot rebooted: start again.

use std::collections::VecDeque;

pub struct BootClock {
    window_ns: u64,
    /// (arrival, arrival - boot), oldest first.
    samples: VecDeque<(u64, i64)>,
    last_boot_ns: Option<u64>,
}

impl BootClock {
    pub fn new(window_ns: u64) -> Self {
        Self {
            window_ns,
            samples: VecDeque::new(),
            last_boot_ns: None,
        }
    }

    /// Learns from a message stamped `boot_ms` that arrived at `arrival_ns` (companion clock),
    /// and returns its stamp on the companion clock.
    pub fn stamp(&mut self, boot_ms: u32, arrival_ns: u64) -> u64 {
        let boot_ns = u64::from(boot_ms) * 1_000_000;
        // A reboot (more than a second back; stamps from different streams may cross a little).
        if self
            .last_boot_ns
            .is_some_and(|last| boot_ns + 1_000_000_000 < last)
        {
            self.samples.clear();
        }
        self.last_boot_ns = Some(self.last_boot_ns.map_or(boot_ns, |l| l.max(boot_ns)));
        let offset = arrival_ns as i64 - boot_ns as i64;
        while self
            .samples
            .front()
            .is_some_and(|(t, _)| arrival_ns.saturating_sub(*t) > self.window_ns)
        {
            self.samples.pop_front();
        }
        // Keep only samples that could still be the minimum: a monotonic deque.
        while self.samples.back().is_some_and(|(_, o)| *o >= offset) {
            self.samples.pop_back();
        }
        self.samples.push_back((arrival_ns, offset));
        let best = self.samples.front().map_or(offset, |(_, o)| *o);
        (boot_ns as i64 + best).max(0) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_least_delayed_message_sets_the_offset() {
        let mut clock = BootClock::new(10_000_000_000);
        let start = 5_000_000_000u64;
        // Latencies of 10 ms plus up to 8 ms of jitter.
        let mut worst = 0i64;
        for k in 0..500u64 {
            let boot_ms = (k * 20) as u32;
            let latency = 10_000_000 + (k * 7_919 % 8) * 1_000_000;
            let stamp = clock.stamp(boot_ms, start + u64::from(boot_ms) * 1_000_000 + latency);
            let truth = start + u64::from(boot_ms) * 1_000_000;
            if k > 20 {
                worst = worst.max((stamp as i64 - truth as i64).abs());
            }
        }
        // Once a minimum-latency message was seen, stamps are off by that latency only.
        assert_eq!(worst, 10_000_000);
    }

    #[test]
    fn a_reboot_starts_over() {
        let mut clock = BootClock::new(10_000_000_000);
        clock.stamp(600_000, 700_000_000_000);
        // Rebooted: boot time back near zero, at a later arrival time.
        let stamp = clock.stamp(1_000, 800_000_000_000);
        assert_eq!(stamp, 800_000_000_000);
    }

    #[test]
    fn old_samples_leave_the_window() {
        let mut clock = BootClock::new(1_000_000_000);
        clock.stamp(0, 1_000_000); // 1 ms latency, once
                                   // Later everything is 50 ms late (a slower link); after the window the offset follows.
        let mut last = 0;
        for k in 1..200u32 {
            last = clock.stamp(k * 10, u64::from(k) * 10_000_000 + 50_000_000);
        }
        assert_eq!(last, 199 * 10_000_000 + 50_000_000);
    }
}
