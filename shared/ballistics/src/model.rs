use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

/// Air resistance on the payload, per unit mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum Drag {
    /// Vacuum: a parabola.
    None,
    /// The paper's eq 1: `a = -k (v - w)`; k in 1/s. Has a closed form.
    Linear { k_per_s: f64 },
    /// `a = -c |v - w| (v - w)`; c in 1/m (c = rho Cd A / 2m). Numerical only.
    Quadratic { c_per_m: f64 },
}

impl Drag {
    /// The same model with its coefficient times `factor` (a payload of another shape or mass).
    pub fn scaled(self, factor: f64) -> Self {
        match self {
            Drag::None => Drag::None,
            Drag::Linear { k_per_s } => Drag::Linear {
                k_per_s: k_per_s * factor,
            },
            Drag::Quadratic { c_per_m } => Drag::Quadratic {
                c_per_m: c_per_m * factor,
            },
        }
    }
}

/// The air the payload falls through.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    pub gravity_m_s2: f64,
    pub drag: Drag,
    /// Steady wind, NED; the payload drifts with it.
    pub wind_ned_m_s: Vector3<f64>,
}

impl Environment {
    pub fn new(drag: Drag, wind_ned_m_s: Vector3<f64>) -> Self {
        Self {
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            drag,
            wind_ned_m_s,
        }
    }

    /// Paper eq 1 (and its quadratic variant): the payload's acceleration at `velocity`.
    pub fn acceleration(&self, velocity: &Vector3<f64>) -> Vector3<f64> {
        let gravity = Vector3::new(0.0, 0.0, self.gravity_m_s2);
        let relative = velocity - self.wind_ned_m_s;
        gravity
            - match self.drag {
                Drag::None => Vector3::zeros(),
                Drag::Linear { k_per_s } => relative * k_per_s,
                Drag::Quadratic { c_per_m } => relative * (c_per_m * relative.norm()),
            }
    }
}

/// Position and velocity of the payload, NED.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PayloadState {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
}
