//! Keeping the world in step with a clock: which of its steps real time has reached, and the
//! cadence of what is published at a rate of the world's time (the truth).

use std::time::Duration;

/// A rate in the world's time: due at 0, then a period after each time it was due. After a jump
/// in time, one period on from the jump: never twice for one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cadence {
    period_s: f64,
    next_s: f64,
}

impl Cadence {
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period_s: 1.0 / rate_hz,
            next_s: 0.0,
        }
    }

    /// Whether it is due at `t_s`; if so, the next one is scheduled.
    pub fn due(&mut self, t_s: f64) -> bool {
        // Steps land on the period's instants up to rounding.
        if t_s + 1e-9 < self.next_s {
            return false;
        }
        self.next_s = (self.next_s + self.period_s).max(t_s + self.period_s);
        true
    }
}

/// The world's fixed steps against the wall clock: a step is due once real time has reached
/// its end, and none past the scenario's end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealTime {
    pub step_s: f64,
    pub end_s: f64,
}

impl RealTime {
    pub fn step_due(&self, world_s: f64, wall_s: f64) -> bool {
        world_s + self.step_s <= wall_s.min(self.end_s)
    }

    /// No step is left before the scenario's end.
    pub fn ended(&self, world_s: f64) -> bool {
        world_s + self.step_s > self.end_s
    }

    /// How long until the next step is due (zero when it already is).
    pub fn until_next_step(&self, world_s: f64, wall_s: f64) -> Duration {
        Duration::from_secs_f64((world_s + self.step_s - wall_s).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cadence_is_due_at_its_rate_on_a_finer_step_grid() {
        let mut truth = Cadence::new(50.0);
        let due: Vec<usize> = (0..=200).filter(|&k| truth.due(k as f64 * 0.005)).collect();
        // Every fourth 5 ms step, 0 included: 51 in the closed second.
        assert_eq!(due, (0..=200).step_by(4).collect::<Vec<_>>());
    }

    #[test]
    fn after_a_jump_a_cadence_is_due_once_then_a_period_on() {
        let mut truth = Cadence::new(10.0);
        assert!(truth.due(0.0));
        assert!(truth.due(5.0));
        assert!(!truth.due(5.0) && !truth.due(5.09));
        assert!(truth.due(5.1));
    }

    #[test]
    fn steps_follow_the_wall_clock_up_to_the_end() {
        let pace = RealTime {
            step_s: 0.005,
            end_s: 1.0,
        };
        let mut world_s = 0.0;
        let mut steps = 0;
        // Half a step past the 100th, away from rounding at the boundary.
        while pace.step_due(world_s, 0.5025) {
            world_s += pace.step_s;
            steps += 1;
        }
        assert_eq!(steps, 100);
        assert_eq!(
            pace.until_next_step(world_s, 0.498),
            Duration::from_secs_f64(world_s + 0.005 - 0.498)
        );
        assert_eq!(pace.until_next_step(world_s, 0.6), Duration::ZERO);
        while pace.step_due(world_s, 10.0) {
            world_s += pace.step_s;
        }
        // The last step that fits: within one step of the end, and nothing left after it.
        assert!(world_s <= 1.0 + 1e-9 && world_s > 1.0 - 0.0051, "{world_s}");
        assert!(pace.ended(world_s));
    }
}
