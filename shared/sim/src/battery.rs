//! A flight battery good enough for the vehicle's status: a LiPo pack whose open-circuit
//! voltage falls linearly with its charge and sags with the current through its internal
//! resistance, drained by a current that depends on whether the vehicle is flying.

/// A 4S 5000 mAh pack on a 2 kg quadrotor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    pub cells: u32,
    pub capacity_mah: f64,
    /// Per cell, at full charge and empty (open circuit).
    pub full_cell_v: f64,
    pub empty_cell_v: f64,
    pub internal_resistance_ohm: f64,
    consumed_mah: f64,
}

impl Default for Battery {
    fn default() -> Self {
        Self {
            cells: 4,
            capacity_mah: 5000.0,
            full_cell_v: 4.2,
            empty_cell_v: 3.3,
            internal_resistance_ohm: 0.015,
            consumed_mah: 0.0,
        }
    }
}

/// The draw: hovering, idling armed on the ground, or only the electronics.
pub fn current_a(armed: bool, airborne: bool) -> f64 {
    match (armed, airborne) {
        (true, true) => 18.0,
        (true, false) => 1.5,
        (false, _) => 0.4,
    }
}

impl Battery {
    /// `current_a` drawn for `dt_s`.
    pub fn drain(&mut self, current_a: f64, dt_s: f64) {
        self.consumed_mah =
            (self.consumed_mah + current_a * dt_s.max(0.0) / 3.6).min(self.capacity_mah);
    }

    pub fn consumed_mah(&self) -> f64 {
        self.consumed_mah
    }

    /// Charge left, 0..1.
    pub fn charge(&self) -> f64 {
        1.0 - self.consumed_mah / self.capacity_mah
    }

    /// The pack's voltage while `current_a` flows.
    pub fn voltage_v(&self, current_a: f64) -> f64 {
        let cell = self.empty_cell_v + (self.full_cell_v - self.empty_cell_v) * self.charge();
        f64::from(self.cells) * cell - current_a * self.internal_resistance_ohm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_hour_at_five_amps_empties_a_5000_mah_pack_and_the_voltage_follows() {
        let mut b = Battery::default();
        assert!((b.voltage_v(0.0) - 16.8).abs() < 1e-12);
        // 18 A through 15 mOhm: 0.27 V of sag.
        assert!((b.voltage_v(18.0) - 16.53).abs() < 1e-12);
        for _ in 0..1800 {
            b.drain(5.0, 1.0);
        }
        assert!((b.consumed_mah() - 2500.0).abs() < 1e-9);
        assert!((b.charge() - 0.5).abs() < 1e-12);
        assert!((b.voltage_v(0.0) - 4.0 * 3.75).abs() < 1e-12);
        b.drain(5.0, 3600.0);
        assert_eq!(b.charge(), 0.0, "no charge below empty");
    }
}
