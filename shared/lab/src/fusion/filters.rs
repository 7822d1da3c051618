//! The seven filters of Tab. 3 by name, in the table's order: the paper's five (KF, AUKF, EKF,
//! the improved KF, DAC-KF) and our two variants (DAC-CV, DAC-IMM).

use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct Filters<T> {
    pub kf: T,
    pub aukf: T,
    pub ekf: T,
    pub improved_kf: T,
    pub dac_kf: T,
    pub dac_cv: T,
    pub dac_imm: T,
}

impl<T> Filters<T> {
    /// The paper's five.
    pub fn paper(&self) -> [&T; 5] {
        [
            &self.kf,
            &self.aukf,
            &self.ekf,
            &self.improved_kf,
            &self.dac_kf,
        ]
    }

    /// All seven, in the table's order.
    pub fn all(&self) -> [&T; 7] {
        let [kf, aukf, ekf, improved_kf, dac_kf] = self.paper();
        [
            kf,
            aukf,
            ekf,
            improved_kf,
            dac_kf,
            &self.dac_cv,
            &self.dac_imm,
        ]
    }

    pub fn map<U>(&self, mut f: impl FnMut(&T) -> U) -> Filters<U> {
        Filters {
            kf: f(&self.kf),
            aukf: f(&self.aukf),
            ekf: f(&self.ekf),
            improved_kf: f(&self.improved_kf),
            dac_kf: f(&self.dac_kf),
            dac_cv: f(&self.dac_cv),
            dac_imm: f(&self.dac_imm),
        }
    }
}
