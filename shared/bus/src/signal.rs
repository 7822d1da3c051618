//! The wake-up signal of the queue-based transports (in-process and Zenoh).

use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use crate::Wake;

/// A counter of deliveries with a condition variable. Waiting compares against the count seen
/// at the last wait, so a delivery between a `try_recv` and the next wait is never lost.
#[derive(Debug, Default)]
pub struct Signal {
    deliveries: Mutex<u64>,
    changed: Condvar,
}

impl Signal {
    pub(crate) fn notify(&self) {
        let mut deliveries = self.deliveries.lock().unwrap_or_else(|e| e.into_inner());
        *deliveries += 1;
        self.changed.notify_all();
    }

    /// Waits until the count differs from `*seen`, then updates `*seen`.
    pub(crate) fn wait_past(&self, seen: &mut u64, timeout: Duration) -> Wake {
        let deadline = Instant::now() + timeout;
        let mut deliveries = self.deliveries.lock().unwrap_or_else(|e| e.into_inner());
        while *deliveries == *seen {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Wake::Timeout;
            }
            deliveries = self
                .changed
                .wait_timeout(deliveries, left)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        *seen = *deliveries;
        Wake::Data
    }
}
