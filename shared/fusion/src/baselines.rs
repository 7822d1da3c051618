//! The baselines of the paper's Tab. 3 that are not the position-state KF: the EKF of [9] and
//! the adaptive UKF of [16]. The paper gives no equations for either; the forms implemented are
//! written down in docs/fusion.md.
//!
//! Both track a ground target with the constant-velocity state `[n, e, v_n, v_e]` and white
//! acceleration noise; the down coordinate is the observed ground's.

use nalgebra::{
    Matrix2, Matrix3, Matrix3x4, Matrix4, Matrix4x2, SMatrix, Vector2, Vector3, Vector4,
};
use serde::{Deserialize, Serialize};

use crate::filter::{StepError, Update};
use crate::Observation;

/// `F(dt)` and `Q(dt)` of the constant-velocity model with acceleration noise density `q`.
pub(crate) fn constant_velocity(dt: f64, q: f64) -> (Matrix4<f64>, Matrix4<f64>) {
    let mut f = Matrix4::identity();
    f[(0, 2)] = dt;
    f[(1, 3)] = dt;
    let (a, b, c) = (dt.powi(3) / 3.0 * q, dt.powi(2) / 2.0 * q, dt * q);
    let mut m = Matrix4::zeros();
    for i in 0..2 {
        m[(i, i)] = a;
        m[(i, i + 2)] = b;
        m[(i + 2, i)] = b;
        m[(i + 2, i + 2)] = c;
    }
    (f, m)
}

/// A ground target on the constant-velocity model: what both baselines estimate.
#[derive(Debug, Clone)]
pub struct CvTrack {
    /// `[n, e, v_n, v_e]`.
    pub state: Vector4<f64>,
    pub covariance: Matrix4<f64>,
    /// The down coordinate of the ground where it was last seen.
    pub ground_down_m: f64,
    pub last_ns: u64,
}

impl CvTrack {
    pub(crate) fn start(first: &Observation, position_var_m2: f64) -> Self {
        Self {
            state: Vector4::new(first.point_ned_m.x, first.point_ned_m.y, 0.0, 0.0),
            covariance: Matrix4::from_diagonal(&Vector4::new(
                position_var_m2,
                position_var_m2,
                4.0,
                4.0,
            )),
            ground_down_m: first.point_ned_m.z,
            last_ns: first.stamp_ns,
        }
    }

    pub(crate) fn commit(
        &mut self,
        state: Vector4<f64>,
        covariance: Matrix4<f64>,
        observation: &Observation,
    ) {
        self.state = state;
        self.covariance = covariance;
        self.ground_down_m = observation.point_ned_m.z;
        self.last_ns = observation.stamp_ns;
    }
}

pub(crate) fn elapsed_s(observation: &Observation, last_ns: u64) -> Result<f64, StepError> {
    if !observation.point_ned_m.iter().all(|v| v.is_finite()) {
        return Err(StepError::NotFinite);
    }
    if observation.stamp_ns <= last_ns {
        return Err(StepError::OutOfOrder {
            stamp_ns: observation.stamp_ns,
            last_ns,
        });
    }
    Ok((observation.stamp_ns - last_ns) as f64 * 1e-9)
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EkfConfig {
    /// Angular noise of the line of sight, per component of its unit vector.
    pub los_sigma_rad: f64,
    /// Acceleration noise density of the target, m^2/s^3.
    pub acceleration_psd: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self {
            los_sigma_rad: 0.005,
            acceleration_psd: 0.5,
        }
    }
}

/// [9]'s EKF: the measurement is the line of sight from the camera, a unit vector, which is
/// nonlinear in the target's position and smooth everywhere (unlike azimuth/elevation angles,
/// which are singular when looking straight down).
#[derive(Debug, Clone)]
pub struct Ekf {
    config: EkfConfig,
    track: CvTrack,
}

/// Chi-square 99.9% for 2 degrees of freedom (a unit vector's, a ground position's).
pub(crate) const GATE_NIS_2DOF: f64 = 13.82;

impl Ekf {
    pub fn new(config: EkfConfig, first: &Observation) -> Result<Self, StepError> {
        let camera = first.camera_ned_m.ok_or(StepError::NoCamera)?;
        let range = (first.point_ned_m - camera).norm();
        let position_var = (config.los_sigma_rad * range * 3.0).powi(2);
        Ok(Self {
            config,
            track: CvTrack::start(first, position_var),
        })
    }

    fn line_of_sight(
        &self,
        position: &Vector4<f64>,
        camera: &Vector3<f64>,
    ) -> (Vector3<f64>, Matrix3x4<f64>) {
        let delta = Vector3::new(position.x, position.y, self.track.ground_down_m) - camera;
        let range = delta.norm();
        let u = delta / range;
        // d u / d p = (I - u u^T) / |d|, for the north and east columns of the state.
        let projector = (Matrix3::identity() - u * u.transpose()) / range;
        let mut h = Matrix3x4::zeros();
        h.fixed_view_mut::<3, 2>(0, 0)
            .copy_from(&projector.fixed_view::<3, 2>(0, 0));
        (u, h)
    }

    pub fn step(&mut self, observation: &Observation) -> Result<Update, StepError> {
        let dt = elapsed_s(observation, self.track.last_ns)?;
        let camera = observation.camera_ned_m.ok_or(StepError::NoCamera)?;
        let measured = (observation.point_ned_m - camera).normalize();
        let (f, q) = constant_velocity(dt, self.config.acceleration_psd);
        let predicted = f * self.track.state;
        let predicted_cov = f * self.track.covariance * f.transpose() + q;
        let (expected, h) = self.line_of_sight(&predicted, &camera);
        let r = Matrix3::identity() * self.config.los_sigma_rad.powi(2);
        let innovation = measured - expected;
        let s = h * predicted_cov * h.transpose() + r;
        let s_inverse = s.try_inverse().ok_or(StepError::NotFinite)?;
        let nis = (innovation.transpose() * s_inverse * innovation)[0];
        if !nis.is_finite() {
            return Err(StepError::NotFinite);
        }
        if nis > GATE_NIS_2DOF {
            return Err(StepError::OutsideGate {
                nis,
                gate: GATE_NIS_2DOF,
            });
        }
        let gain: SMatrix<f64, 4, 3> = predicted_cov * h.transpose() * s_inverse;
        let keep = Matrix4::identity() - gain * h;
        let covariance = keep * predicted_cov * keep.transpose() + gain * r * gain.transpose();
        self.track
            .commit(predicted + gain * innovation, covariance, observation);
        Ok(Update {
            nis,
            gain: gain[(0, 0)],
        })
    }

    pub fn track(&self) -> &CvTrack {
        &self.track
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AukfConfig {
    /// Initial measurement noise per axis, m^2; adapted from the innovations afterwards.
    pub initial_measurement_m2: f64,
    pub acceleration_psd: f64,
    /// Sage-Husa forgetting factor b (0.95-0.99); `None` keeps R fixed (a plain UKF).
    pub forgetting: Option<f64>,
}

impl Default for AukfConfig {
    fn default() -> Self {
        Self {
            initial_measurement_m2: 0.25,
            acceleration_psd: 0.5,
            forgetting: Some(0.97),
        }
    }
}

/// Scaled unscented transform weights for a 4-dimensional state (Van der Merwe).
struct SigmaWeights {
    lambda: f64,
    mean: [f64; 9],
    cov: [f64; 9],
}

fn sigma_weights() -> SigmaWeights {
    let (n, alpha, beta, kappa) = (4.0, 0.5, 2.0, 0.0);
    let lambda = alpha * alpha * (n + kappa) - n;
    let edge = 1.0 / (2.0 * (n + lambda));
    let mut mean = [edge; 9];
    let mut cov = [edge; 9];
    mean[0] = lambda / (n + lambda);
    cov[0] = mean[0] + (1.0 - alpha * alpha + beta);
    SigmaWeights { lambda, mean, cov }
}

fn sigma_points(
    x: &Vector4<f64>,
    p: &Matrix4<f64>,
    lambda: f64,
) -> Result<[Vector4<f64>; 9], StepError> {
    let root = ((p + p.transpose()) * (0.5 * (4.0 + lambda)))
        .cholesky()
        .ok_or(StepError::NotFinite)?
        .l();
    let mut points = [*x; 9];
    for i in 0..4 {
        points[1 + i] = x + root.column(i);
        points[5 + i] = x - root.column(i);
    }
    Ok(points)
}

/// [16]'s AUKF: an unscented KF on the constant-velocity model, measuring the observed ground
/// position, with the measurement noise estimated online by a Sage-Husa estimator.
#[derive(Debug, Clone)]
pub struct Aukf {
    config: AukfConfig,
    track: CvTrack,
    measurement_cov: Matrix2<f64>,
    updates: i32,
}

/// The adapted R is kept at least this per axis, so one lucky streak cannot make it singular.
const MIN_MEASUREMENT_M2: f64 = 1e-4;

impl Aukf {
    pub fn new(config: AukfConfig, first: &Observation) -> Self {
        let r = config.initial_measurement_m2;
        Self {
            config,
            track: CvTrack::start(first, r),
            measurement_cov: Matrix2::identity() * r,
            updates: 0,
        }
    }

    pub fn step(&mut self, observation: &Observation) -> Result<Update, StepError> {
        let dt = elapsed_s(observation, self.track.last_ns)?;
        let w = sigma_weights();
        let (f, q) = constant_velocity(dt, self.config.acceleration_psd);
        let propagated =
            sigma_points(&self.track.state, &self.track.covariance, w.lambda)?.map(|x| f * x);
        let predicted: Vector4<f64> = (0..9).map(|i| propagated[i] * w.mean[i]).sum();
        let mut predicted_cov = q;
        for (point, weight) in propagated.iter().zip(w.cov) {
            let d = point - predicted;
            predicted_cov += d * d.transpose() * weight;
        }
        let points = sigma_points(&predicted, &predicted_cov, w.lambda)?;
        let measure = |x: &Vector4<f64>| Vector2::new(x.x, x.y);
        let expected: Vector2<f64> = (0..9).map(|i| measure(&points[i]) * w.mean[i]).sum();
        let mut spread = Matrix2::zeros();
        let mut cross = Matrix4x2::zeros();
        for (point, weight) in points.iter().zip(w.cov) {
            let dz = measure(point) - expected;
            spread += dz * dz.transpose() * weight;
            cross += (point - predicted) * dz.transpose() * weight;
        }
        let innovation = observation.point_ned_m.xy() - expected;
        let s = spread + self.measurement_cov;
        let s_inverse = s.try_inverse().ok_or(StepError::NotFinite)?;
        let nis = (innovation.transpose() * s_inverse * innovation)[0];
        if nis > GATE_NIS_2DOF {
            return Err(StepError::OutsideGate {
                nis,
                gate: GATE_NIS_2DOF,
            });
        }
        let gain = cross * s_inverse;
        let covariance = predicted_cov - gain * s * gain.transpose();
        self.track
            .commit(predicted + gain * innovation, covariance, observation);
        if let Some(b) = self.config.forgetting {
            // Sage-Husa with fading memory d_k = (1-b)/(1-b^(k+1)). The classic innovation form
            // `y y^T - H P^- H^T` goes negative while P is still large and then locks the filter
            // out behind its own gate; the residual form `e e^T + H P^+ H^T`, with the residual
            // e after the update, is positive by construction and estimates the same R.
            self.updates += 1;
            let d = (1.0 - b) / (1.0 - b.powi(self.updates + 1));
            let residual = observation.point_ned_m.xy() - measure(&self.track.state);
            let posterior = self.track.covariance.fixed_view::<2, 2>(0, 0).into_owned();
            let estimate = residual * residual.transpose() + posterior;
            let mut adapted = self.measurement_cov * (1.0 - d) + estimate * d;
            let floored = adapted.diagonal().map(|v| v.max(MIN_MEASUREMENT_M2));
            adapted.set_diagonal(&floored);
            self.measurement_cov = adapted;
        }
        Ok(Update {
            nis,
            gain: gain[(0, 0)],
        })
    }

    pub fn track(&self) -> &CvTrack {
        &self.track
    }

    pub fn measurement_cov(&self) -> Matrix2<f64> {
        self.measurement_cov
    }
}

/// The linear KF on the same model, for checking the unscented one.
#[cfg(test)]
pub(crate) fn linear_cv_step(
    x: &mut Vector4<f64>,
    p: &mut Matrix4<f64>,
    z: Vector2<f64>,
    dt: f64,
    q: f64,
    r: f64,
) {
    let (f, qm) = constant_velocity(dt, q);
    let h = nalgebra::Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
    let xp = f * *x;
    let pp = f * *p * f.transpose() + qm;
    let s = h * pp * h.transpose() + Matrix2::identity() * r;
    let k = pp * h.transpose() * s.try_inverse().unwrap();
    *x = xp + k * (z - h * xp);
    *p = (Matrix4::identity() - k * h) * pp;
}

#[cfg(test)]
mod tests;
