//! The gripper's servo output as the autopilot reports it in SERVO_OUTPUT_RAW: the instant it
//! reaches the release pulse width is the instant the payload starts to fall. The autopilot
//! sets the pulse at once (`AP_Gripper_Servo::release`) and stamps each report with its
//! microseconds since boot as it sends it, so the pulse changed between the last report that
//! held and the first that opened, both on the autopilot's clock, not at their arrival.

use mavlink::dialects::ardupilotmega::SERVO_OUTPUT_RAW_DATA;
use serde::{Deserialize, Serialize};
use trackdrop_runtime::{require, Invalid};

/// The gripper's output in deploy/ardupilot-sitl.parm (SERVO9, function 28), at ArduPilot's
/// GRIP_GRAB and GRIP_RELEASE defaults (`GRIPPER_GRAB_PWM_DEFAULT` 1900 and
/// `GRIPPER_RELEASE_PWM_DEFAULT` 1100, `libraries/AP_Gripper/AP_Gripper.cpp`); the simulator's
/// vehicle half drives the same.
pub const SITL_GRIPPER_SERVO: u8 = 9;
pub const GRIP_GRAB_PWM: u16 = 1900;
pub const GRIP_RELEASE_PWM: u16 = 1100;

/// Which output drives the gripper and its two pulse widths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GripperOutput {
    /// SERVOn, 1..=16.
    pub channel: u8,
    /// ArduPilot's GRIP_GRAB and GRIP_RELEASE.
    pub grab_pwm: u16,
    pub release_pwm: u16,
}

impl Default for GripperOutput {
    fn default() -> Self {
        Self {
            channel: SITL_GRIPPER_SERVO,
            grab_pwm: GRIP_GRAB_PWM,
            release_pwm: GRIP_RELEASE_PWM,
        }
    }
}

impl GripperOutput {
    pub fn validate(&self) -> Result<(), Invalid> {
        require(
            (1..=16).contains(&self.channel),
            "channel",
            self.channel,
            "is not a servo output (1..16)",
        )?;
        require(
            self.grab_pwm != self.release_pwm,
            "release_pwm",
            self.release_pwm,
            "is grab_pwm too",
        )
    }

    /// The configured channel's pulse width in `report`; 0 is an output nobody drives.
    pub fn pwm(&self, report: &SERVO_OUTPUT_RAW_DATA) -> u16 {
        let r = report;
        let outputs = [
            r.servo1_raw,
            r.servo2_raw,
            r.servo3_raw,
            r.servo4_raw,
            r.servo5_raw,
            r.servo6_raw,
            r.servo7_raw,
            r.servo8_raw,
            r.servo9_raw,
            r.servo10_raw,
            r.servo11_raw,
            r.servo12_raw,
            r.servo13_raw,
            r.servo14_raw,
            r.servo15_raw,
            r.servo16_raw,
        ];
        outputs[usize::from(self.channel.clamp(1, 16)) - 1]
    }

    /// At or past the release pulse width, on the side away from the grab one.
    fn releases(&self, pwm: u16) -> bool {
        match self.grab_pwm > self.release_pwm {
            true => pwm <= self.release_pwm,
            false => pwm >= self.release_pwm,
        }
    }
}

/// What one report says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reading {
    /// The output is not driven (0): no servo function on it.
    Undriven,
    Held,
    /// The output reached the release pulse width at this report, after holding.
    Opened,
    Open,
}

#[derive(Debug, Default)]
pub struct GripperWatch {
    /// The output was seen holding the payload: only then is a release pulse an opening.
    held: bool,
    opened: bool,
}

impl GripperWatch {
    pub fn read(&mut self, output: &GripperOutput, report: &SERVO_OUTPUT_RAW_DATA) -> Reading {
        let pwm = output.pwm(report);
        if pwm == 0 {
            return Reading::Undriven;
        }
        match (output.releases(pwm), self.opened) {
            (false, _) => {
                self.held = true;
                Reading::Held
            }
            (true, false) if self.held => {
                self.opened = true;
                Reading::Opened
            }
            (true, _) => Reading::Open,
        }
    }

    pub fn opened(&self) -> bool {
        self.opened
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(channel9_us: u16) -> SERVO_OUTPUT_RAW_DATA {
        SERVO_OUTPUT_RAW_DATA {
            servo1_raw: 1500,
            servo9_raw: channel9_us,
            ..Default::default()
        }
    }

    #[test]
    fn the_output_opens_once_after_holding() {
        let output = GripperOutput::default();
        let mut watch = GripperWatch::default();
        // Open from the start is not a release: nothing was held.
        assert_eq!(watch.read(&output, &report(1100)), Reading::Open);
        assert_eq!(watch.read(&output, &report(1900)), Reading::Held);
        assert_eq!(watch.read(&output, &report(1100)), Reading::Opened);
        assert_eq!(watch.read(&output, &report(1100)), Reading::Open);
        assert_eq!(watch.read(&output, &report(1900)), Reading::Held);
        // A grab and a second release do not make a second payload.
        assert_eq!(watch.read(&output, &report(1100)), Reading::Open);
        assert!(watch.opened());
    }

    #[test]
    fn a_reversed_servo_opens_upward_and_an_undriven_one_says_so() {
        let output = GripperOutput {
            channel: 9,
            grab_pwm: 1000,
            release_pwm: 2000,
        };
        let mut watch = GripperWatch::default();
        assert_eq!(watch.read(&output, &report(0)), Reading::Undriven);
        assert_eq!(watch.read(&output, &report(1000)), Reading::Held);
        assert_eq!(watch.read(&output, &report(1600)), Reading::Held);
        assert_eq!(watch.read(&output, &report(2000)), Reading::Opened);
        assert!(GripperOutput {
            channel: 17,
            ..output
        }
        .validate()
        .is_err());
    }
}
