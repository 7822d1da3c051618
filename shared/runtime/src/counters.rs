use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use trackdrop_messages::Counters;

/// A service's message counters, shared by its outboxes and its loop, reported in heartbeats.
#[derive(Debug, Clone, Default)]
pub struct SharedCounters(Arc<[AtomicU64; 4]>);

const RECEIVED: usize = 0;
const PUBLISHED: usize = 1;
const REJECTED: usize = 2;
const STALE: usize = 3;

impl SharedCounters {
    pub fn received(&self) {
        self.0[RECEIVED].fetch_add(1, Ordering::Relaxed);
    }

    pub fn published(&self) {
        self.0[PUBLISHED].fetch_add(1, Ordering::Relaxed);
    }

    /// Malformed or invalid input, dropped.
    pub fn rejected(&self) {
        self.0[REJECTED].fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a rejected input and logs why; a flood of bad input is logged at the 1st, 2nd,
    /// 4th, 8th... occurrence, so it cannot drown the log.
    pub fn reject(&self, why: &dyn core::fmt::Display) {
        let count = self.0[REJECTED].fetch_add(1, Ordering::Relaxed) + 1;
        if count.is_power_of_two() {
            tracing::warn!(rejected_so_far = count, "rejected input: {why}");
        }
    }

    /// Too old or out of order, dropped.
    pub fn stale(&self) {
        self.0[STALE].fetch_add(1, Ordering::Relaxed);
    }

    pub fn snapshot(&self) -> Counters {
        let get = |i: usize| self.0[i].load(Ordering::Relaxed);
        Counters {
            received: get(RECEIVED),
            published: get(PUBLISHED),
            rejected: get(REJECTED),
            stale: get(STALE),
        }
    }
}
