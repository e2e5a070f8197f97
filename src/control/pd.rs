//! The PD boundary law of eq. (15), literally and with the feedforward of eq. (11).

use nalgebra::Vector2;

use crate::control::{Controller, Gains, LawDescription, LinearLaw, static_equilibrium};
use crate::error::{Error, Result};
use crate::model::{Arm, HModel, NoH, flatten_finite};

/// The literal PD law of Theorem 1, eq. (15): `τ = −K1 e − K2 ė`, `e = κ − κ_d`,
/// `K1 = diag(k_1θ^i, k_1q^i)`, `K2 = diag(k_2θ^i, k_2q^i)` per segment ([`Gains`]).
///
/// Without the feedforward `τ_d` of eq. (11) this law does **not** reach `κ_d`: the arm
/// settles where `EI*κ − (2/l)h(κ, 0) = −c*K1(κ − κ_d)`, see [`Pd::offset_equilibrium`].
/// The paper's proof works on `Δτ = τ − τ_d` (eqs. 12, 14); use [`PdFeedforward`] for the
/// law the proof is about.
#[derive(Debug, Clone, PartialEq)]
pub struct Pd {
    gains: Gains,
    target: Vec<f64>,
}

impl Pd {
    /// `τ = −k1 (κ − κ_d) − k2 κ̇` (`K_j = k_j·I` on every segment) with one target
    /// `κ_d = (κ_θd, κ_qd)` per segment.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite gain (`k1`, `k2`) or a
    /// non-finite target entry.
    pub fn new(k1: f64, k2: f64, target: &[Vector2<f64>]) -> Result<Self> {
        Self::with_gains(Gains::uniform(target.len(), k1, k2)?, target)
    }

    /// `τ = −K1 (κ − κ_d) − K2 κ̇` with diagonal per-segment, per-component gains.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] (field `gains`) unless there is one gain row per target;
    /// [`Error::InvalidParameter`] for a non-finite target entry.
    pub fn with_gains(gains: Gains, target: &[Vector2<f64>]) -> Result<Self> {
        if gains.n_segments() != target.len() {
            return Err(Error::DimensionMismatch {
                field: "gains".into(),
                expected: target.len(),
                found: gains.n_segments(),
            });
        }
        Ok(Pd { gains, target: flatten_finite("target", target)? })
    }

    /// The gains `K1`, `K2`.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The target `κ_d` in the flat layout `[κ_θ1d, κ_q1d, …]`.
    pub fn target(&self) -> &[f64] {
        &self.target
    }

    /// The equilibrium this law converges to on `arm` under `h` ([theory §3](crate::theory#3-control)): the root of
    /// `(EI* + c*k1) κ − (2/l) h(κ, 0) = c*k1 κ_d`. With `h = 0` it is
    /// `κ_ss = c*k1 κ_d / (EI* + c*k1) ≠ κ_d`. Whether the loop actually reaches it depends
    /// on its stability (see the `stability` module).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if the target does not fit `arm`;
    /// [`Error::NoConvergence`] if no equilibrium is found near the linear one.
    pub fn offset_equilibrium(&self, arm: &Arm, h: &dyn HModel) -> Result<Vec<Vector2<f64>>> {
        self.check(arm)?;
        // The equilibrium without h is the natural starting point, and exact when h = 0.
        let guess = self.law().rest_guess(arm);
        static_equilibrium(arm, h, self, &guess)
    }

    fn law(&self) -> LinearLaw<'_> {
        LinearLaw { gains: &self.gains, target: &self.target, feedforward: None }
    }

    fn write_torque(&self, kappa: &[f64], dkappa: &[f64], tau: &mut [f64]) {
        let rows = tau.iter_mut().zip(kappa).zip(dkappa).zip(&self.target).zip(self.gains.k1()).zip(self.gains.k2());
        for (((((t, k), dk), kd), k1), k2) in rows {
            *t = pd_torque(*k1, *k2, *k, *kd, *dk);
        }
    }
}

impl Controller for Pd {
    fn torque(&self, _t: f64, kappa: &[f64], dkappa: &[f64], _state: &[f64], tau: &mut [f64]) {
        self.write_torque(kappa, dkappa, tau);
    }

    fn linear_law(&self) -> Option<LinearLaw<'_>> {
        Some(self.law())
    }

    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Linear(self.law())
    }

    fn check(&self, arm: &Arm) -> Result<()> {
        arm.check_len("target", self.target.len() / 2)
    }
}

/// PD with feedforward, `τ = τ_d − K1 e − K2 ė`: the law the proof of Theorem 1 analyses
/// (eqs. 12, 14). `τ_d` solves the static balance (11),
/// `EI* κ_d − (2/l) h_nom(κ_d, 0) = c* τ_d`, for a *nominal* h-model that may differ from
/// the plant's true h; a mismatch leaves a residual offset.
#[derive(Debug, Clone, PartialEq)]
pub struct PdFeedforward {
    pd: Pd,
    tau_d: Vec<f64>,
}

impl PdFeedforward {
    /// Feedforward computed from eq. (11) with the nominal model `nominal`.
    ///
    /// # Errors
    /// As [`Pd::new`]; [`Error::DimensionMismatch`] if the target does not fit `arm`;
    /// [`Error::Unsupported`] if a segment has `c* = 0` (it cannot be actuated, so no `τ_d`
    /// exists).
    pub fn new(arm: &Arm, k1: f64, k2: f64, target: &[Vector2<f64>], nominal: &dyn HModel) -> Result<Self> {
        Self::with_gains(arm, Gains::uniform(target.len(), k1, k2)?, target, nominal)
    }

    /// Feedforward from eq. (11) with the nominal model `nominal`, and diagonal
    /// per-segment, per-component gains (`τ_d` does not depend on them).
    ///
    /// # Errors
    /// As [`Pd::with_gains`] and [`PdFeedforward::new`].
    pub fn with_gains(arm: &Arm, gains: Gains, target: &[Vector2<f64>], nominal: &dyn HModel) -> Result<Self> {
        let pd = Pd::with_gains(gains, target)?;
        pd.check(arm)?;
        nominal.check(arm)?;
        let n2 = pd.target.len();
        let h = nominal.eval(arm, &pd.target, &vec![0.0; n2]);
        let mut tau_d = vec![0.0; n2];
        for (i, s) in arm.segments().iter().enumerate() {
            if s.input_gain() == 0.0 {
                return Err(Error::Unsupported(format!(
                    "segment {i} has c* = 0 (elastic = 0): no feedforward torque can hold a target"
                )));
            }
            for k in 2 * i..2 * i + 2 {
                tau_d[k] = s.holding_torque(pd.target[k], h[k]);
            }
        }
        Ok(PdFeedforward { pd, tau_d })
    }

    /// Feedforward that ignores h: `τ_d = EI* κ_d / c*` (eq. 11 with `h_nom = 0`).
    ///
    /// # Errors
    /// As [`PdFeedforward::new`].
    pub fn linear(arm: &Arm, k1: f64, k2: f64, target: &[Vector2<f64>]) -> Result<Self> {
        Self::new(arm, k1, k2, target, &NoH)
    }

    /// The PD part.
    pub fn pd(&self) -> &Pd {
        &self.pd
    }

    /// The feedforward torque `τ_d` (flat layout).
    pub fn feedforward(&self) -> &[f64] {
        &self.tau_d
    }
}

impl Controller for PdFeedforward {
    fn torque(&self, _t: f64, kappa: &[f64], dkappa: &[f64], _state: &[f64], tau: &mut [f64]) {
        // One fused pass (this runs in every stage of every step): the same arithmetic,
        // in the same order, as `write_torque` followed by `+= τ_d`.
        let g = &self.pd.gains;
        let rows = tau.iter_mut().zip(kappa).zip(dkappa).zip(&self.pd.target).zip(&self.tau_d);
        for (((((t, k), dk), kd), d), (k1, k2)) in rows.zip(g.k1().iter().zip(g.k2())) {
            *t = pd_torque(*k1, *k2, *k, *kd, *dk) + d;
        }
    }

    fn check(&self, arm: &Arm) -> Result<()> {
        self.pd.check(arm)
    }

    fn linear_law(&self) -> Option<LinearLaw<'_>> {
        Some(LinearLaw { feedforward: Some(&self.tau_d), ..self.pd.law() })
    }

    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Linear(LinearLaw { feedforward: Some(&self.tau_d), ..self.pd.law() })
    }
}

/// One component of the PD law of eq. (15), `−k1 (κ − κ_d) − k2 κ̇`: the one formula
/// [`Pd`], [`PdFeedforward`] and the fused right-hand side of
/// [`ClosedLoop`](crate::ClosedLoop) evaluate, so they agree bit for bit.
#[inline(always)]
pub(crate) fn pd_torque(k1: f64, k2: f64, kappa: f64, target: f64, dkappa: f64) -> f64 {
    -k1 * (kappa - target) - k2 * dkappa
}
