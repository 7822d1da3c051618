//! Independent runs over the cores: each run depends on its index alone (its seed), and the
//! results come back in index order, so a campaign gives the same report whatever the number
//! of threads.

use std::num::NonZeroUsize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// How many threads a campaign runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Threads(NonZeroUsize);

impl Threads {
    pub const ONE: Self = Self(NonZeroUsize::MIN);

    pub fn new(count: NonZeroUsize) -> Self {
        Self(count)
    }

    /// One per core the process may use.
    pub fn all_cores() -> Self {
        Self(std::thread::available_parallelism().unwrap_or(NonZeroUsize::MIN))
    }

    pub fn count(self) -> usize {
        self.0.get()
    }
}

/// `run(i)` for every `i` in `0..runs`, on `threads` threads, in index order. Each thread takes
/// the next index not yet taken, so a slow run does not hold up a share of the others;
/// `progress` is called once after each run, from whichever thread ran it.
pub fn map_runs<T: Send>(
    runs: usize,
    threads: Threads,
    run: impl Fn(usize) -> T + Sync,
    progress: &(dyn Fn() + Sync),
) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let done = Mutex::new(Vec::with_capacity(runs));
    std::thread::scope(|scope| {
        for _ in 0..threads.count().min(runs) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= runs {
                    break;
                }
                let result = run(i);
                progress();
                done.lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .push((i, result));
            });
        }
    });
    let mut done = done
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, result)| result).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_index_runs_once_and_the_results_come_back_in_order_whatever_the_threads() {
        // Uneven work, so that the threads finish out of order.
        let work = |i: usize| {
            let spin = (0..(i * 7919) % 13 * 10_000).fold(0usize, |a, k| a ^ k);
            std::hint::black_box(spin);
            i * i
        };
        let count = AtomicUsize::new(0);
        let progress = || {
            count.fetch_add(1, Ordering::Relaxed);
        };
        let one = map_runs(37, Threads::ONE, work, &progress);
        let four = map_runs(
            37,
            Threads::new(NonZeroUsize::new(4).unwrap()),
            work,
            &progress,
        );
        assert_eq!(one, (0..37).map(|i| i * i).collect::<Vec<_>>());
        assert_eq!(four, one);
        assert_eq!(count.load(Ordering::Relaxed), 74);
    }

    #[test]
    fn more_threads_than_runs_and_no_runs_are_both_fine() {
        let many = Threads::new(NonZeroUsize::new(8).unwrap());
        assert_eq!(map_runs(2, many, |i| i, &|| {}), vec![0, 1]);
        assert!(map_runs(0, many, |i| i, &|| {}).is_empty());
    }
}
