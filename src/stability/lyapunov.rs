//! `V` along a simulated trajectory (eq. 19, or any certificate's `P`) and the envelope
//! test `V(t) ≤ V(0) e^{−rate·t}` (eq. 34, sharpened).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::flatten_finite;
use crate::stability::Certificate;
use crate::trajectory::Trajectory;

/// The worst point of a trajectory relative to a certificate's envelope.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvelopeCheck {
    /// `max_{k ≥ 1} V(t_k) / (V(t_0) e^{−rate (t_k − t_0)})` (the first sample's ratio is 1
    /// by construction; 0 for a single-sample trajectory); `≤ 1` (up to integration error)
    /// when the envelope holds.
    pub worst_ratio: f64,
    /// The time of the worst ratio.
    pub worst_time: f64,
    /// `V(t_0)`.
    pub v0: f64,
    /// `V(t_k)` at every sample.
    pub values: Vec<f64>,
}

impl EnvelopeCheck {
    /// `true` when `worst_ratio ≤ 1 + tol`.
    pub fn holds(&self, tol: f64) -> bool {
        self.worst_ratio <= 1.0 + tol
    }
}

impl Certificate {
    /// `V = Σ_k x_kᵀ P_k x_k` (`P_k` the matrix of component `k`, see [`Certificate::lyapunov`]) at the flat state `state` (`[κ | κ̇]`, length `4N`)
    /// for the flat target `target` (`κ_d`, length `2N`); for the paper's checks this is
    /// eq. (19) summed over components.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when the lengths do not match the certificate's `N`.
    pub fn lyapunov_value(&self, state: &[f64], target: &[f64]) -> Result<f64> {
        let n = self.n_segments();
        if state.len() != 4 * n {
            return Err(Error::DimensionMismatch { field: "state".into(), expected: 4 * n, found: state.len() });
        }
        if target.len() != 2 * n {
            return Err(Error::DimensionMismatch { field: "target".into(), expected: n, found: target.len() / 2 });
        }
        Ok(self.v_unchecked(state, target))
    }

    pub(crate) fn v_unchecked(&self, state: &[f64], target: &[f64]) -> f64 {
        let n2 = target.len();
        let mut v = 0.0;
        for k in 0..n2 {
            let p = self.component_matrix(k);
            let (e, de) = (state[k] - target[k], state[n2 + k]);
            v += p[0][0] * e * e + (p[0][1] + p[1][0]) * e * de + p[1][1] * de * de;
        }
        v
    }

    /// `V(t_k)` along `trajectory` and the worst ratio to the envelope
    /// `V(t_0) e^{−rate (t_k − t_0)}` (eq. 34 with this certificate's rate), for the target
    /// `κ_d` the run was driven to.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when trajectory, target and certificate disagree on `N`;
    /// [`Error::InvalidParameter`] for a non-finite target or an empty trajectory.
    pub fn envelope(&self, trajectory: &Trajectory, target: &[Vector2<f64>]) -> Result<EnvelopeCheck> {
        let target = flatten_finite("target", target)?;
        let n = self.n_segments();
        if trajectory.n_segments() != n {
            return Err(Error::DimensionMismatch {
                field: "trajectory".into(),
                expected: n,
                found: trajectory.n_segments(),
            });
        }
        if trajectory.is_empty() {
            return Err(Error::invalid("trajectory.len", 0.0, "needs at least one sample"));
        }
        let values: Vec<f64> =
            (0..trajectory.len()).map(|k| self.lyapunov_value(trajectory.state(k), &target)).collect::<Result<_>>()?;
        let times = trajectory.times();
        let v0 = values[0];
        let mut check = EnvelopeCheck { worst_ratio: 0.0, worst_time: times[0], v0, values: Vec::new() };
        // The first sample has ratio 1 by construction; the worst is taken after it.
        for (k, &v) in values.iter().enumerate().skip(1) {
            let env = v0 * (-self.rate * (times[k] - times[0])).exp();
            let ratio = if env > 0.0 {
                v / env
            } else if v.abs() == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            if ratio > check.worst_ratio || ratio.is_nan() {
                check.worst_ratio = ratio;
                check.worst_time = times[k];
            }
        }
        check.values = values;
        Ok(check)
    }
}
