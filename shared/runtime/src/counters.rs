use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use trackdrop_messages::{BoundedVec, Counters, FixedStr, RejectionCount, MAX_REJECTION_REASONS};

/// A service's message counters, shared by its outboxes and its loop, reported in heartbeats.
#[derive(Debug, Clone, Default)]
pub struct SharedCounters {
    counts: Arc<[AtomicU64; 4]>,
    reasons: Arc<Mutex<Reasons>>,
}

const RECEIVED: usize = 0;
const PUBLISHED: usize = 1;
const REJECTED: usize = 2;
const STALE: usize = 3;

/// Distinct reasons kept apart; past this, new ones share one line so a fuzzer's variety
/// cannot grow the table without bound.
const MAX_DISTINCT_REASONS: usize = 32;
const OTHER_REASONS: &str = "other reasons";

#[derive(Debug, Default)]
struct Reasons(Vec<(String, u64)>);

impl Reasons {
    /// Counts one more of `key`; returns its count.
    fn count(&mut self, key: String) -> u64 {
        let key = match self.0.iter().any(|(k, _)| *k == key) {
            false if self.0.len() >= MAX_DISTINCT_REASONS => OTHER_REASONS.to_owned(),
            _ => key,
        };
        match self.0.iter_mut().find(|(k, _)| *k == key) {
            Some((_, n)) => {
                *n += 1;
                *n
            }
            None => {
                self.0.push((key, 1));
                1
            }
        }
    }
}

/// `why` with its numbers left out ("release arrived 212 ms past its validity" and "... 90 ms
/// ..." are one fault).
fn reason_key(why: &str) -> String {
    let mut key = String::with_capacity(why.len());
    let mut in_number = false;
    for c in why.chars() {
        let part_of_number = c.is_ascii_digit() || (in_number && c == '.');
        if part_of_number && !in_number {
            key.push('#');
        } else if !part_of_number {
            key.push(c);
        }
        in_number = part_of_number;
    }
    key
}

impl SharedCounters {
    pub fn received(&self) {
        self.counts[RECEIVED].fetch_add(1, Ordering::Relaxed);
    }

    pub fn published(&self) {
        self.counts[PUBLISHED].fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a rejected input under its reason and logs why. Each reason is logged at its 1st,
    /// 2nd, 4th, 8th... occurrence, so a flood of one kind can neither drown the log nor hide
    /// the first occurrence of another.
    pub fn reject(&self, why: &dyn core::fmt::Display) {
        let why = why.to_string();
        let (count, total) = self.count_rejection(&why);
        if count.is_power_of_two() {
            tracing::warn!(
                this_reason_so_far = count,
                rejected_so_far = total,
                "rejected input: {why}"
            );
        }
    }

    /// Counts a rejected input under its reason, for a caller that logs each one itself;
    /// returns the reason's count and the total.
    pub fn count_rejection(&self, why: &str) -> (u64, u64) {
        let total = self.counts[REJECTED].fetch_add(1, Ordering::Relaxed) + 1;
        let count = self
            .reasons
            .lock()
            .map_or(total, |mut r| r.count(reason_key(why)));
        (count, total)
    }

    /// Too old or out of order, dropped.
    pub fn stale(&self) {
        self.counts[STALE].fetch_add(1, Ordering::Relaxed);
    }

    pub fn snapshot(&self) -> Counters {
        let get = |i: usize| self.counts[i].load(Ordering::Relaxed);
        Counters {
            received: get(RECEIVED),
            published: get(PUBLISHED),
            rejected: get(REJECTED),
            stale: get(STALE),
        }
    }

    /// The most frequent reasons for rejection, most frequent first.
    pub fn rejections(&self) -> BoundedVec<RejectionCount, MAX_REJECTION_REASONS> {
        let mut counts = self.reasons.lock().map(|r| r.0.clone()).unwrap_or_default();
        counts.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
        BoundedVec::from_iter_truncating(counts.into_iter().map(|(reason, count)| RejectionCount {
            reason: FixedStr::truncated(&reason),
            count,
        }))
        .0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_are_counted_apart_with_their_numbers_left_out() {
        assert_eq!(
            reason_key("release arrived 212 ms past its validity"),
            "release arrived # ms past its validity"
        );
        assert_eq!(reason_key("speed 3.25 m/s, 2 left"), "speed # m/s, # left");
        let counters = SharedCounters::default();
        for _ in 0..50 {
            counters.reject(&"GIMBAL_DEVICE_ATTITUDE_STATUS with a non-finite value");
        }
        counters.reject(&"release arrived 212 ms past its validity: not sent");
        counters.reject(&"release arrived 90 ms past its validity: not sent");
        assert_eq!(counters.snapshot().rejected, 52);
        let reasons = counters.rejections();
        let got: Vec<_> = reasons
            .iter()
            .map(|r| (r.reason.as_str(), r.count))
            .collect();
        assert_eq!(
            got,
            [
                ("GIMBAL_DEVICE_ATTITUDE_STATUS with a non-finite value", 50),
                ("release arrived # ms past its validity: not sent", 2),
            ]
        );
    }

    #[test]
    fn a_variety_past_the_table_shares_one_line_and_the_heartbeat_keeps_the_most_frequent() {
        let counters = SharedCounters::default();
        for i in 0..MAX_DISTINCT_REASONS + 5 {
            let name: String = (0..=i).map(|_| 'x').collect();
            counters.reject(&name);
        }
        let reasons = counters.rejections();
        assert_eq!(reasons.len(), MAX_REJECTION_REASONS);
        assert_eq!(reasons.as_slice()[0].reason.as_str(), OTHER_REASONS);
        assert_eq!(reasons.as_slice()[0].count, 5);
    }
}
