//! Restart decisions, as a pure function of exits and time: tested without processes.

use std::collections::VecDeque;

use crate::{RestartPolicy, ServiceSpec};
use trackdrop_runtime::EXIT_CONFIG;

/// How a service's process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// Exit status 0.
    Clean,
    Code(i32),
    Signal(i32),
    /// The supervisor killed it for missing its heartbeats.
    Hung,
}

impl Exit {
    pub fn is_failure(self) -> bool {
        self != Exit::Clean
    }

    /// Exit code as the health table shows it: negative for a signal.
    pub fn as_code(self) -> i32 {
        match self {
            Exit::Clean => 0,
            Exit::Code(code) => code,
            Exit::Signal(signal) => -signal,
            Exit::Hung => -libc::SIGKILL,
        }
    }
}

/// Exit code 2 (bad command line) and 78 (bad config) mean the deploy file is wrong: starting
/// the same command again cannot help.
const USAGE_ERROR: i32 = 2;
const CONFIG_ERROR: i32 = EXIT_CONFIG as i32;

#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    RestartAt {
        at_ns: u64,
    },
    /// The policy does not restart this exit.
    Stay {
        reason: String,
    },
    GiveUp {
        reason: String,
    },
}

/// A run that lasted this long counts as healthy: the backoff starts from its first step again.
const STABLE_RUN_NS: u64 = 10_000_000_000;

#[derive(Debug, Clone)]
pub struct RestartTracker {
    policy: RestartPolicy,
    initial_ns: u64,
    max_ns: u64,
    max_restarts: u32,
    window_ns: u64,
    restarts: VecDeque<u64>,
    consecutive_failures: u32,
}

impl RestartTracker {
    pub fn new(spec: &ServiceSpec) -> Self {
        Self {
            policy: spec.restart,
            initial_ns: spec.backoff_initial_ms * 1_000_000,
            max_ns: spec.backoff_max_ms * 1_000_000,
            max_restarts: spec.max_restarts,
            window_ns: (spec.restart_window_s * 1e9) as u64,
            restarts: VecDeque::new(),
            consecutive_failures: 0,
        }
    }

    pub fn on_exit(&mut self, exit: Exit, now_ns: u64, ran_for_ns: u64) -> Decision {
        if let Exit::Code(code @ (USAGE_ERROR | CONFIG_ERROR)) = exit {
            return Decision::GiveUp {
                reason: format!("exit code {code}: the command line or config is wrong"),
            };
        }
        let restart = match self.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => exit.is_failure(),
            RestartPolicy::Always => true,
        };
        if !restart {
            return Decision::Stay {
                reason: format!("restart = {:?} after {exit:?}", self.policy),
            };
        }
        while self
            .restarts
            .front()
            .is_some_and(|&t| now_ns.saturating_sub(t) > self.window_ns)
        {
            self.restarts.pop_front();
        }
        if self.restarts.len() >= self.max_restarts as usize {
            return Decision::GiveUp {
                reason: format!(
                    "{} restarts within {} s",
                    self.restarts.len(),
                    self.window_ns / 1_000_000_000
                ),
            };
        }
        self.consecutive_failures = if ran_for_ns >= STABLE_RUN_NS {
            1
        } else {
            self.consecutive_failures + 1
        };
        let doublings = (self.consecutive_failures - 1).min(32);
        let delay = self
            .initial_ns
            .saturating_mul(1 << doublings)
            .min(self.max_ns);
        self.restarts.push_back(now_ns);
        Decision::RestartAt {
            at_ns: now_ns + delay,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn spec(restart: RestartPolicy) -> ServiceSpec {
        toml::from_str::<ServiceSpec>(&format!(
            "name = \"x\"\nbinary = \"x\"\nrestart = \"{}\"\nmax_restarts = 3\nrestart_window_s = 10.0",
            match restart {
                RestartPolicy::Never => "never",
                RestartPolicy::OnFailure => "on-failure",
                RestartPolicy::Always => "always",
            }
        ))
        .unwrap()
    }

    #[test]
    fn backoff_doubles_from_the_initial_delay_up_to_the_maximum() {
        let mut tracker = RestartTracker::new(&ServiceSpec {
            max_restarts: 100,
            backoff_max_ms: 1_000,
            ..spec(RestartPolicy::Always)
        });
        let delays: Vec<u64> = (0..6)
            .map(|i| match tracker.on_exit(Exit::Signal(9), i * MS, MS) {
                Decision::RestartAt { at_ns } => (at_ns - i * MS) / MS,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(delays, [100, 200, 400, 800, 1000, 1000]);
    }

    #[test]
    fn a_stable_run_resets_the_backoff() {
        let mut tracker = RestartTracker::new(&spec(RestartPolicy::Always));
        tracker.on_exit(Exit::Code(1), 0, MS);
        tracker.on_exit(Exit::Code(1), MS, MS);
        let decision = tracker.on_exit(Exit::Code(1), 20_000 * MS, STABLE_RUN_NS);
        assert_eq!(decision, Decision::RestartAt { at_ns: 20_100 * MS });
    }

    #[test]
    fn too_many_restarts_within_the_window_give_up_but_old_ones_are_forgotten() {
        let mut tracker = RestartTracker::new(&spec(RestartPolicy::Always));
        for i in 0..3 {
            assert!(matches!(
                tracker.on_exit(Exit::Code(1), i * MS, MS),
                Decision::RestartAt { .. }
            ));
        }
        assert!(matches!(
            tracker.on_exit(Exit::Code(1), 3 * MS, MS),
            Decision::GiveUp { .. }
        ));
        let later = 11_000 * MS;
        assert!(matches!(
            tracker.on_exit(Exit::Code(1), later, MS),
            Decision::RestartAt { .. }
        ));
    }

    #[test]
    fn on_failure_restarts_a_crash_but_not_a_clean_exit() {
        let mut tracker = RestartTracker::new(&spec(RestartPolicy::OnFailure));
        assert!(matches!(
            tracker.on_exit(Exit::Clean, 0, MS),
            Decision::Stay { .. }
        ));
        assert!(matches!(
            tracker.on_exit(Exit::Signal(9), 0, MS),
            Decision::RestartAt { .. }
        ));
        assert!(matches!(
            tracker.on_exit(Exit::Hung, 0, MS),
            Decision::RestartAt { .. }
        ));
    }

    #[test]
    fn never_stays_down() {
        let mut tracker = RestartTracker::new(&spec(RestartPolicy::Never));
        assert!(matches!(
            tracker.on_exit(Exit::Signal(9), 0, MS),
            Decision::Stay { .. }
        ));
    }

    #[test]
    fn a_config_error_is_not_restarted() {
        let mut tracker = RestartTracker::new(&spec(RestartPolicy::Always));
        assert!(matches!(
            tracker.on_exit(Exit::Code(78), 0, MS),
            Decision::GiveUp { .. }
        ));
        assert!(matches!(
            tracker.on_exit(Exit::Code(2), 0, MS),
            Decision::GiveUp { .. }
        ));
    }
}
