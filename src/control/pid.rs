//! A PID boundary law: eq. (15) plus integral action, the integral carried as a continuous
//! state of the closed loop.

use std::borrow::Cow;

use nalgebra::Vector2;

use crate::control::{Controller, LawDescription, pd_torque};
use crate::error::{Result, require_non_negative};
use crate::model::{Arm, flatten_finite};

/// `τ = −K1 e − K2 ė − Ki z`, `ż = e = κ − κ_d`, `K_j = k_j·I`: the PD of eq. (15) with
/// integral action. The integral `z` (one entry per component, `2N` in all) is a
/// continuous state of the closed loop ([`Controller::state_dim`]), integrated with the
/// arm; it starts at zero.
///
/// Not in the paper. Where the literal PD settles at an offset (the static balance
/// `EI*κ − (2/l)h = −c*K1 e` has `e ≠ 0` at rest), the integral grows until `e = 0`: the
/// rest point is `κ = κ_d`, `z = (EI*κ_d − (2/l)h(κ_d, 0))/(c* ki)`, with no model of `h`
/// in the law. The Lyapunov certificates of [`crate::stability`] cover the PD laws only.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    k1: f64,
    k2: f64,
    ki: f64,
    target: Vec<f64>,
}

impl Pid {
    /// `τ = −k1 (κ − κ_d) − k2 κ̇ − ki ∫(κ − κ_d)` with one target per segment.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a negative or
    /// non-finite gain (`k1`, `k2`, `ki`) or a non-finite target entry.
    pub fn new(k1: f64, k2: f64, ki: f64, target: &[Vector2<f64>]) -> Result<Self> {
        require_non_negative("k1", k1)?;
        require_non_negative("k2", k2)?;
        require_non_negative("ki", ki)?;
        Ok(Pid { k1, k2, ki, target: flatten_finite("target", target)? })
    }

    /// The gains `(k1, k2, ki)`.
    pub fn gains(&self) -> (f64, f64, f64) {
        (self.k1, self.k2, self.ki)
    }
}

impl Controller for Pid {
    fn torque(&self, _t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], tau: &mut [f64]) {
        let rows = tau.iter_mut().zip(kappa).zip(dkappa).zip(&self.target).zip(state);
        for ((((t, k), dk), kd), z) in rows {
            *t = pd_torque(self.k1, self.k2, *k, *kd, *dk) - self.ki * z;
        }
    }

    fn state_dim(&self) -> usize {
        self.target.len()
    }

    fn state_derivative(&self, _t: f64, kappa: &[f64], _dkappa: &[f64], _state: &[f64], dstate: &mut [f64]) {
        for ((dz, k), kd) in dstate.iter_mut().zip(kappa).zip(&self.target) {
            *dz = k - kd;
        }
    }

    /// Refused by the certificates, which cover memoryless PD laws: the integral state
    /// changes the closed loop's order and its rest point.
    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Unsupported(Cow::Borrowed(
            "a PID law: its integral is a controller state, which the certificates (memoryless PD) do not cover",
        ))
    }

    fn check(&self, arm: &Arm) -> Result<()> {
        arm.check_len("target", self.target.len() / 2)
    }
}
