//! The one clock abstraction: nothing else reads the time, so a simulator or a test can drive it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Monotonic time in nanoseconds, on one base shared by every process of the stack.
pub trait Clock: Send + Sync {
    fn now_ns(&self) -> u64;
}

/// `CLOCK_MONOTONIC`: the same base in every process on the machine, unlike `Instant`, whose
/// base is private to the process. It does not jump when the wall clock is set.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }
}

/// Wall-clock time (UTC) in nanoseconds since 1970, for what the ground and the vehicle must
/// agree on without a shared monotonic clock (an authorization's expiry) and for log times.
/// Data stamps never use it.
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// [`unix_ns`] in milliseconds.
pub fn unix_ms() -> u64 {
    unix_ns() / 1_000_000
}

/// A clock that moves only when told to: for tests and the simulator.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    now_ns: Arc<AtomicU64>,
}

impl ManualClock {
    pub fn new(start_ns: u64) -> Self {
        Self {
            now_ns: Arc::new(AtomicU64::new(start_ns)),
        }
    }

    pub fn set_ns(&self, now_ns: u64) {
        self.now_ns.store(now_ns, Ordering::SeqCst);
    }

    pub fn advance_ns(&self, by_ns: u64) {
        self.now_ns.fetch_add(by_ns, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_goes_back() {
        let clock = MonotonicClock;
        let mut last = clock.now_ns();
        for _ in 0..1000 {
            let now = clock.now_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn manual_clock_moves_only_when_told_and_clones_share_time() {
        let clock = ManualClock::new(5);
        let view = clock.clone();
        assert_eq!(view.now_ns(), 5);
        clock.advance_ns(10);
        assert_eq!(view.now_ns(), 15);
    }
}
