//! The payload's release as the companion can follow it: the planner's command, its sending,
//! the autopilot's answer, and the autopilot's word that the load let go (ArduPilot's gripper
//! says "Gripper load released" once its servo has moved, `AP_Gripper_Servo::update_gripper`
//! in `libraries/AP_Gripper/AP_Gripper_Servo.cpp`; a release servo shows in SERVO_OUTPUT_RAW).

use mavlink::dialects::ardupilotmega::SERVO_OUTPUT_RAW_DATA;
use trackdrop_messages::{
    CommandOutcome, PayloadState, PayloadStatus, ReleaseCommand, ReleaseEvidence,
};

use crate::outbound::ReleaseMethod;

/// What ArduPilot's gripper says once the load is off (`AP_Gripper_Servo.cpp`).
pub const GRIPPER_RELEASED_TEXT: &str = "Gripper load released";
/// What it says at the release command, as its servo starts to move.
pub const GRIPPER_RELEASING_TEXT: &str = "Gripper load releasing";

#[derive(Debug, Clone, PartialEq)]
pub struct PayloadTracker {
    method: ReleaseMethod,
    status: PayloadStatus,
    changed: bool,
}

impl PayloadTracker {
    pub fn new(method: ReleaseMethod) -> Self {
        Self {
            method,
            status: PayloadStatus::default(),
            changed: true,
        }
    }

    /// The status now (its header is the publisher's).
    pub fn status(&self) -> PayloadStatus {
        self.status
    }

    /// Whether the status changed since the last call.
    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    fn set(&mut self, state: PayloadState) {
        self.changed |= self.status.state != state;
        self.status.state = state;
    }

    /// The planner decided a release, sent at `sent_ns` (`None`: not sent, too late).
    pub fn requested(&mut self, command: &ReleaseCommand, sent_ns: Option<u64>) {
        if self.status.state == PayloadState::Released {
            return;
        }
        self.status.requested_ns = command.header.stamp_ns;
        self.status.track_id = command.track_id;
        self.status.plan_seq = command.plan_seq;
        self.changed = true;
        match sent_ns {
            Some(at) => {
                self.status.sent_ns = at;
                self.status.answered_ns = 0;
                self.set(PayloadState::ReleaseSent);
            }
            None => {
                self.status.outcome = CommandOutcome::TooLate;
                self.set(PayloadState::ReleaseFailed);
            }
        }
    }

    /// The release command's end (or IN_PROGRESS on the way). ACCEPTED after IN_PROGRESS is
    /// PX4's gripper saying it is done (`payload_deliverer.cpp`, `handle_vehicle_command`,
    /// and `gripper.cpp`, `Gripper::update`: ACCEPTED once `PD_GRIPPER_TO` has passed).
    pub fn answered(&mut self, outcome: CommandOutcome, now_ns: u64) {
        if self.status.state == PayloadState::Released {
            return;
        }
        let in_progress = self.status.outcome == CommandOutcome::InProgress
            && self.status.state == PayloadState::ReleaseSent;
        if in_progress && outcome == CommandOutcome::Accepted {
            self.status.outcome = outcome;
            return self.released(ReleaseEvidence::FinalAck, now_ns);
        }
        self.status.outcome = outcome;
        self.status.answered_ns = now_ns;
        self.changed = true;
        self.set(match outcome {
            CommandOutcome::Accepted => PayloadState::ReleaseAccepted,
            CommandOutcome::InProgress => PayloadState::ReleaseSent,
            _ => PayloadState::ReleaseFailed,
        });
    }

    fn released(&mut self, evidence: ReleaseEvidence, now_ns: u64) {
        if self.status.state != PayloadState::Released {
            self.status.released_ns = now_ns;
            self.status.evidence = evidence;
            self.set(PayloadState::Released);
        }
    }

    /// A STATUSTEXT from the autopilot.
    pub fn text(&mut self, text: &str, now_ns: u64) {
        if matches!(self.method, ReleaseMethod::Gripper { .. }) && text == GRIPPER_RELEASED_TEXT {
            self.released(ReleaseEvidence::StatusText, now_ns);
        }
    }

    /// The servo outputs: a release servo at its release pulse width (within 50 us) has let
    /// go, once a release was asked for (it may sit there before a flight).
    pub fn servo(&mut self, servo: &SERVO_OUTPUT_RAW_DATA, now_ns: u64) {
        let ReleaseMethod::Servo { channel, pwm_us } = self.method else {
            return;
        };
        let outputs = [
            servo.servo1_raw,
            servo.servo2_raw,
            servo.servo3_raw,
            servo.servo4_raw,
            servo.servo5_raw,
            servo.servo6_raw,
            servo.servo7_raw,
            servo.servo8_raw,
            servo.servo9_raw,
            servo.servo10_raw,
            servo.servo11_raw,
            servo.servo12_raw,
            servo.servo13_raw,
            servo.servo14_raw,
            servo.servo15_raw,
            servo.servo16_raw,
        ];
        // SERVO_OUTPUT_RAW carries outputs 1-8 on port 0 and 9-16 on port 1.
        let index = usize::from(channel).checked_sub(1 + 8 * usize::from(servo.port));
        let output = index.and_then(|i| outputs.get(i)).copied();
        let asked = self.status.sent_ns > 0;
        if asked && output.is_some_and(|pwm| pwm.abs_diff(pwm_us) <= 50) {
            self.released(ReleaseEvidence::ServoOutput, now_ns);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(stamp_ns: u64) -> ReleaseCommand {
        let mut c = ReleaseCommand {
            track_id: 7,
            plan_seq: 42,
            ..Default::default()
        };
        c.header.stamp_ns = stamp_ns;
        c
    }

    #[test]
    fn a_gripper_release_goes_sent_accepted_released_with_its_times() {
        let mut p = PayloadTracker::new(ReleaseMethod::Gripper { instance: 1 });
        assert!(p.take_changed(), "the first status is news");
        assert_eq!(p.status().state, PayloadState::Held);
        p.text(GRIPPER_RELEASED_TEXT, 5);
        assert_eq!(
            p.status().state,
            PayloadState::Released,
            "the autopilot's word is the payload's state, asked or not"
        );
        let mut p = PayloadTracker::new(ReleaseMethod::Gripper { instance: 1 });
        p.requested(&command(100), Some(110));
        p.answered(CommandOutcome::Accepted, 130);
        p.text("Gripper load releasing", 131);
        assert_eq!(p.status().state, PayloadState::ReleaseAccepted);
        p.text(GRIPPER_RELEASED_TEXT, 640);
        let s = p.status();
        assert_eq!(s.state, PayloadState::Released);
        assert_eq!(
            (s.requested_ns, s.sent_ns, s.answered_ns, s.released_ns),
            (100, 110, 130, 640)
        );
        assert_eq!((s.track_id, s.plan_seq), (7, 42));
        assert_eq!(s.evidence, ReleaseEvidence::StatusText);
        // Nothing after the release undoes it.
        p.answered(CommandOutcome::Failed, 700);
        p.requested(&command(800), Some(800));
        assert_eq!(p.status(), s);
    }

    #[test]
    fn refused_and_late_releases_leave_it_held_and_say_why() {
        let mut p = PayloadTracker::new(ReleaseMethod::Gripper { instance: 1 });
        p.requested(&command(100), Some(110));
        p.answered(CommandOutcome::Failed, 120);
        assert_eq!(
            (p.status().state, p.status().outcome),
            (PayloadState::ReleaseFailed, CommandOutcome::Failed)
        );
        p.requested(&command(200), None);
        assert_eq!(p.status().outcome, CommandOutcome::TooLate);
        p.answered(CommandOutcome::InProgress, 300);
        assert_eq!(p.status().state, PayloadState::ReleaseSent);
    }

    #[test]
    fn px4s_gripper_is_done_at_its_final_accepted() {
        let mut p = PayloadTracker::new(ReleaseMethod::Gripper { instance: 1 });
        p.requested(&command(100), Some(100));
        p.answered(CommandOutcome::InProgress, 120);
        assert_eq!(p.status().state, PayloadState::ReleaseSent);
        assert_eq!(p.status().answered_ns, 120, "the first answer's time stays");
        p.answered(CommandOutcome::Accepted, 3_120);
        let s = p.status();
        assert_eq!(
            (s.state, s.evidence),
            (PayloadState::Released, ReleaseEvidence::FinalAck)
        );
        assert_eq!((s.answered_ns, s.released_ns), (120, 3_120));
    }

    #[test]
    fn a_release_servo_at_its_pulse_width_has_let_go() {
        let mut p = PayloadTracker::new(ReleaseMethod::Servo {
            channel: 10,
            pwm_us: 1000,
        });
        let mut servo = SERVO_OUTPUT_RAW_DATA {
            port: 1,
            servo2_raw: 1000,
            ..Default::default()
        };
        p.servo(&servo, 50);
        assert_eq!(p.status().state, PayloadState::Held, "not asked yet");
        p.requested(&command(100), Some(100));
        servo.servo2_raw = 1900;
        p.servo(&servo, 150);
        assert_eq!(p.status().state, PayloadState::ReleaseSent);
        servo.servo2_raw = 1020;
        p.servo(&servo, 200);
        assert_eq!(p.status().state, PayloadState::Released);
        assert_eq!(p.status().evidence, ReleaseEvidence::ServoOutput);
        // Port 0 carries outputs 1-8: output 2 there is not channel 10.
        let mut other = PayloadTracker::new(ReleaseMethod::Servo {
            channel: 10,
            pwm_us: 1000,
        });
        other.requested(&command(100), Some(100));
        other.servo(
            &SERVO_OUTPUT_RAW_DATA {
                port: 0,
                servo2_raw: 1000,
                ..Default::default()
            },
            1,
        );
        assert_eq!(other.status().state, PayloadState::ReleaseSent);
    }
}
