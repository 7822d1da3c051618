//! Commands that wait for their COMMAND_ACK: sent, sent again when the ACK is overdue, given up
//! after the retries, and never sent past their validity (a release decided too long ago would
//! land off the aim point). The sending is the caller's: `send` says whether a command went out,
//! so a moment without a link does not use up a retry.

use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
use trackdrop_messages::CommandOutcome;

/// A command to send and wait on: what it is called in the log, too.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandRequest {
    pub command: MavCmd,
    pub params: [f32; 7],
    pub what: &'static str,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueueConfig {
    /// An ACK later than this after a send is overdue.
    pub timeout_ns: u64,
    /// Sends after the first before giving up.
    pub retries: u32,
    /// How long a command the autopilot answered IN_PROGRESS may take to its final answer
    /// (PX4's gripper answers ACCEPTED after its `PD_GRIPPER_TO`).
    pub in_progress_timeout_ns: u64,
}

/// What became of a command, for the log and the counters.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A newer command of the same kind took the place of one still waiting.
    Replaced {
        what: &'static str,
        by: &'static str,
    },
    /// It arrived after its validity and was not sent.
    ArrivedLate { what: &'static str, late_ms: u64 },
    /// Its validity ran out while it waited for an ACK.
    Expired { what: &'static str, attempts: u32 },
    /// No ACK after every retry (or no final one after IN_PROGRESS).
    GaveUp { what: &'static str, attempts: u32 },
    /// An answer; IN_PROGRESS is not the last one.
    Acknowledged {
        what: &'static str,
        result: MavResult,
        attempts: u32,
    },
}

impl Event {
    /// The command's end as the bus says it, with its name and attempts; `None` for an event
    /// that ends nothing (a replaced command is superseded, not answered).
    pub fn outcome(&self) -> Option<(&'static str, CommandOutcome, u32)> {
        match *self {
            Event::Replaced { .. } => None,
            Event::ArrivedLate { what, .. } => Some((what, CommandOutcome::TooLate, 0)),
            Event::Expired { what, attempts } => Some((what, CommandOutcome::TooLate, attempts)),
            Event::GaveUp { what, attempts } => Some((what, CommandOutcome::NoAnswer, attempts)),
            Event::Acknowledged {
                what,
                result,
                attempts,
            } => Some((what, outcome_of(result), attempts)),
        }
    }
}

/// MAV_RESULT as the bus says it.
pub fn outcome_of(result: MavResult) -> CommandOutcome {
    match result {
        MavResult::MAV_RESULT_ACCEPTED => CommandOutcome::Accepted,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED => CommandOutcome::TemporarilyRejected,
        MavResult::MAV_RESULT_DENIED => CommandOutcome::Denied,
        MavResult::MAV_RESULT_UNSUPPORTED => CommandOutcome::Unsupported,
        MavResult::MAV_RESULT_FAILED => CommandOutcome::Failed,
        MavResult::MAV_RESULT_IN_PROGRESS => CommandOutcome::InProgress,
        MavResult::MAV_RESULT_CANCELLED => CommandOutcome::Cancelled,
        _ => CommandOutcome::Other,
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    request: CommandRequest,
    sent_ns: u64,
    /// The last attempt went out (false: there was no link to send it on).
    delivered: bool,
    attempts: u32,
    valid_until_ns: Option<u64>,
    /// Answered IN_PROGRESS: the autopilot has it; no more sends, wait for the final answer.
    in_progress: bool,
}

/// At most one command of each kind waits: a newer one replaces its own kind only, so a gimbal
/// command never displaces a release waiting for its ACK.
#[derive(Debug)]
pub struct CommandQueue {
    config: QueueConfig,
    pending: Vec<Pending>,
}

impl CommandQueue {
    pub fn new(config: QueueConfig) -> Self {
        Self {
            config,
            pending: Vec::new(),
        }
    }

    /// Sends `request` (confirmation 0) and waits for its ACK, unless `now_ns` is already past
    /// `valid_until_ns`.
    pub fn start(
        &mut self,
        request: CommandRequest,
        now_ns: u64,
        valid_until_ns: Option<u64>,
        mut send: impl FnMut(MavCmd, [f32; 7], u8) -> bool,
    ) -> Option<Event> {
        if let Some(until) = valid_until_ns.filter(|&until| now_ns > until) {
            return Some(Event::ArrivedLate {
                what: request.what,
                late_ms: (now_ns - until) / 1_000_000,
            });
        }
        let replaced = self
            .pending
            .iter()
            .position(|p| p.request.command == request.command)
            .map(|i| Event::Replaced {
                what: self.pending.remove(i).request.what,
                by: request.what,
            });
        let delivered = send(request.command, request.params, 0);
        self.pending.push(Pending {
            request,
            sent_ns: now_ns,
            delivered,
            attempts: u32::from(delivered),
            valid_until_ns,
            in_progress: false,
        });
        replaced
    }

    /// Sends each waiting command again whose ACK is overdue (or at once when the last attempt
    /// found no link), with the attempt count as its confirmation; gives up on those out of
    /// retries or validity.
    pub fn retry(
        &mut self,
        now_ns: u64,
        mut send: impl FnMut(MavCmd, [f32; 7], u8) -> bool,
    ) -> Vec<Event> {
        let (timeout, retries) = (self.config.timeout_ns, self.config.retries);
        let in_progress_timeout = self.config.in_progress_timeout_ns;
        let mut events = Vec::new();
        self.pending.retain_mut(|p| {
            if p.in_progress {
                let waiting = now_ns.saturating_sub(p.sent_ns) < in_progress_timeout;
                if !waiting {
                    events.push(Event::GaveUp {
                        what: p.request.what,
                        attempts: p.attempts,
                    });
                }
                return waiting;
            }
            // A command that went out may still be acknowledged late, valid or not.
            if p.delivered && now_ns.saturating_sub(p.sent_ns) < timeout {
                return true;
            }
            let what = p.request.what;
            if p.valid_until_ns.is_some_and(|t| now_ns > t) {
                events.push(Event::Expired {
                    what,
                    attempts: p.attempts,
                });
                return false;
            }
            if p.attempts > retries {
                events.push(Event::GaveUp {
                    what,
                    attempts: p.attempts,
                });
                return false;
            }
            let confirmation = p.attempts.min(255) as u8;
            p.delivered = send(p.request.command, p.request.params, confirmation);
            p.attempts += u32::from(p.delivered);
            p.sent_ns = now_ns;
            true
        });
        events
    }

    /// A COMMAND_ACK: the waiting command of that kind, if any, is done (or, answered
    /// IN_PROGRESS, waits for its final answer from now on).
    pub fn acknowledged(
        &mut self,
        command: MavCmd,
        result: MavResult,
        now_ns: u64,
    ) -> Option<Event> {
        let i = self
            .pending
            .iter()
            .position(|p| p.request.command == command)?;
        let p = &mut self.pending[i];
        let event = Event::Acknowledged {
            what: p.request.what,
            result,
            attempts: p.attempts,
        };
        if result == MavResult::MAV_RESULT_IN_PROGRESS {
            p.in_progress = true;
            p.sent_ns = now_ns;
        } else {
            self.pending.remove(i);
        }
        Some(event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn queue() -> CommandQueue {
        CommandQueue::new(QueueConfig {
            timeout_ns: 100 * MS,
            retries: 2,
            in_progress_timeout_ns: 1_000 * MS,
        })
    }

    fn request(command: MavCmd, what: &'static str) -> CommandRequest {
        CommandRequest {
            command,
            params: [0.0; 7],
            what,
        }
    }

    #[test]
    fn an_unanswered_command_is_sent_again_with_its_attempt_number_then_given_up() {
        let mut q = queue();
        let mut sent = Vec::new();
        let mut link = |_: MavCmd, _: [f32; 7], confirmation: u8| {
            sent.push(confirmation);
            true
        };
        q.start(
            request(MavCmd::MAV_CMD_DO_SET_MODE, "set GUIDED"),
            0,
            None,
            &mut link,
        );
        assert!(q.retry(50 * MS, &mut link).is_empty(), "not overdue yet");
        q.retry(100 * MS, &mut link);
        q.retry(200 * MS, &mut link);
        let events = q.retry(300 * MS, &mut link);
        assert_eq!(sent, [0, 1, 2]);
        assert_eq!(
            events,
            [Event::GaveUp {
                what: "set GUIDED",
                attempts: 3
            }]
        );
    }

    #[test]
    fn a_link_that_is_down_uses_up_no_retry_and_validity_still_ends_it() {
        let mut q = queue();
        let mut up = false;
        let release = request(MavCmd::MAV_CMD_DO_GRIPPER, "release");
        q.start(release, 0, Some(150 * MS), |_, _, _| up);
        // No link: tried at once on every retry, counting nothing.
        for t in [1, 2, 3] {
            assert!(q.retry(t * MS, |_, _, _| up).is_empty());
        }
        up = true;
        let mut confirmations = Vec::new();
        q.retry(4 * MS, |_, _, c| {
            confirmations.push(c);
            up
        });
        assert_eq!(confirmations, [0], "the first attempt that went out");
        assert_eq!(
            q.retry(160 * MS, |_, _, _| up),
            [Event::Expired {
                what: "release",
                attempts: 1
            }]
        );
        // A release decided too long ago is not sent at all.
        let late = q.start(release, 300 * MS, Some(150 * MS), |_, _, _| panic!("sent"));
        assert_eq!(
            late,
            Some(Event::ArrivedLate {
                what: "release",
                late_ms: 150
            })
        );
    }

    #[test]
    fn each_kind_waits_on_its_own_and_an_ack_ends_its_kind_only() {
        let mut q = queue();
        let send = |_: MavCmd, _: [f32; 7], _: u8| true;
        q.start(
            request(MavCmd::MAV_CMD_DO_GRIPPER, "release"),
            0,
            None,
            send,
        );
        let configure = request(
            MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            "take the gimbal",
        );
        assert_eq!(q.start(configure, 0, None, send), None);
        assert_eq!(
            q.start(configure, 0, None, send),
            Some(Event::Replaced {
                what: "take the gimbal",
                by: "take the gimbal"
            })
        );
        let accepted = MavResult::MAV_RESULT_ACCEPTED;
        assert_eq!(
            q.acknowledged(MavCmd::MAV_CMD_DO_GRIPPER, accepted, 0),
            Some(Event::Acknowledged {
                what: "release",
                result: accepted,
                attempts: 1
            })
        );
        assert_eq!(
            q.acknowledged(MavCmd::MAV_CMD_DO_GRIPPER, accepted, 0),
            None
        );
        assert!(q
            .acknowledged(MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, accepted, 0)
            .is_some());
    }

    #[test]
    fn in_progress_stops_the_retries_and_waits_for_the_final_answer() {
        let mut q = queue();
        let mut sends = 0;
        let release = request(MavCmd::MAV_CMD_DO_GRIPPER, "release");
        q.start(release, 0, Some(150 * MS), |_, _, _| {
            sends += 1;
            true
        });
        let in_progress = MavResult::MAV_RESULT_IN_PROGRESS;
        let event = q.acknowledged(MavCmd::MAV_CMD_DO_GRIPPER, in_progress, 50 * MS);
        assert_eq!(
            event.and_then(|e| e.outcome()),
            Some(("release", CommandOutcome::InProgress, 1))
        );
        // Past the ACK timeout and the release's validity: the autopilot has it, so neither
        // a retry nor an expiry, until the final answer.
        for t in [200, 500, 900] {
            assert!(q.retry(t * MS, |_, _, _| panic!("sent again")).is_empty());
        }
        let accepted = MavResult::MAV_RESULT_ACCEPTED;
        assert_eq!(
            q.acknowledged(MavCmd::MAV_CMD_DO_GRIPPER, accepted, 950 * MS)
                .and_then(|e| e.outcome()),
            Some(("release", CommandOutcome::Accepted, 1))
        );
        assert_eq!(sends, 1);
        // Without a final answer it ends unanswered once the in-progress wait is over.
        q.start(release, 0, None, |_, _, _| true);
        q.acknowledged(MavCmd::MAV_CMD_DO_GRIPPER, in_progress, 0);
        assert!(q.retry(999 * MS, |_, _, _| true).is_empty());
        assert_eq!(
            q.retry(1_000 * MS, |_, _, _| true),
            [Event::GaveUp {
                what: "release",
                attempts: 1
            }]
        );
    }
}
