//! Boundary controllers (Section IV): the PD law of eq. (15), with and without the
//! feedforward `τ_d` of eq. (11), and wrappers for torque saturation and sampling.

mod equilibrium;
mod pd;
mod wrappers;

pub use equilibrium::static_equilibrium;
pub(crate) use pd::pd_torque;
pub use pd::{Pd, PdFeedforward};
pub use wrappers::{Sampled, Saturated};

use std::borrow::Cow;

use crate::error::Result;
use crate::model::Arm;

/// A boundary control law `τ(t, κ, κ̇)` producing one torque 2-vector per segment
/// (eq. 7). Only boundary quantities enter: the terminal curvature of each segment and its
/// rate.
///
/// A continuous-time law implements [`Controller::torque`] only. A discrete-time law also
/// returns a [`Controller::sample_period`]; the simulation then calls
/// [`Controller::sample`] at `t0, t0 + T, t0 + 2T, …` and holds the torque it writes
/// (zero-order hold), restarting the integrator at each sample instant because the
/// right-hand side jumps there.
pub trait Controller: Send + Sync {
    /// Writes the torques `τ` (length `2N`, layout `[τ_θ1, τ_q1, …]`) for curvatures
    /// `kappa` and rates `dkappa` (same layout) at time `t`. Must not allocate.
    fn torque(&self, t: f64, kappa: &[f64], dkappa: &[f64], tau: &mut [f64]);

    /// The sampling period `T` of a discrete-time law, `None` (the default) for a
    /// continuous one.
    fn sample_period(&self) -> Option<f64> {
        None
    }

    /// Called at each sample instant of a discrete-time law with the true state; writes
    /// the torque to hold until the next sample. The default evaluates
    /// [`Controller::torque`]; stateful laws (filters, observers, sensor models) update
    /// their state here.
    fn sample(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], tau: &mut [f64]) {
        self.torque(t, kappa, dkappa, tau)
    }

    /// Checks that the law fits `arm` (one target per segment, …).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`](crate::Error::DimensionMismatch) when it does not.
    fn check(&self, arm: &Arm) -> Result<()> {
        let _ = arm;
        Ok(())
    }

    /// The law as the continuous, time-invariant linear PD of eq. (15), if it is one
    /// (see [`LinearLaw`]). [`ClosedLoop`](crate::ClosedLoop) then fuses it with a
    /// componentwise h-model and eq. (2) into a single pass per evaluation. The default,
    /// `None`, is always correct; a law that returns `Some` must compute exactly what
    /// [`Controller::torque`] writes. Wrappers that change the law (saturation, sampling)
    /// return `None`.
    fn linear_law(&self) -> Option<LinearLaw<'_>> {
        None
    }

    /// What the law is, as far as a certificate can see into it (see [`LawDescription`]).
    /// The loop certificate ([`LoopCertifier`](crate::stability::LoopCertifier)) certifies
    /// only what is described here and refuses the rest with the reason. The default,
    /// [`LawDescription::Unsupported`], is always correct: a user's own law, or a stateful
    /// sensor, filter or observer law, is refused rather than certified as plain PD.
    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Unsupported(Cow::Borrowed(
            "a user Controller type the certifier cannot see into (it does not describe itself)",
        ))
    }
}

/// A control law as a certificate sees it: returned by [`Controller::describe`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum LawDescription<'a> {
    /// The continuous, memoryless PD of eq. (15), with or without a feedforward `τ_d`
    /// ([`Pd`], [`PdFeedforward`]).
    Linear(LinearLaw<'a>),
    /// `inner` clamped per torque component to `[−limit, limit]` ([`Saturated`]).
    Saturated {
        /// The law before the clamp.
        inner: Box<LawDescription<'a>>,
        /// The torque limit, N·m.
        limit: f64,
    },
    /// `inner` evaluated every `period` seconds and held in between ([`Sampled`]).
    Sampled {
        /// The law that is sampled.
        inner: Box<LawDescription<'a>>,
        /// The sampling period `T`, s.
        period: f64,
    },
    /// A law the certifier cannot see into, with the reason.
    Unsupported(Cow<'a, str>),
}

/// `τ_k = −k1 (κ_k − κ_d,k) − k2 κ̇_k`, plus `τ_d,k` when there is a feedforward, for every
/// component `k` (the PD of eq. 15; with eq. 11's `τ_d`, eq. 12). Returned by
/// [`Controller::linear_law`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearLaw<'a> {
    /// Proportional gain `k1`.
    pub k1: f64,
    /// Derivative gain `k2`.
    pub k2: f64,
    /// `κ_d` in the state layout (length `2N`).
    pub target: &'a [f64],
    /// `τ_d` in the torque layout (length `2N`), if the law has a feedforward.
    pub feedforward: Option<&'a [f64]>,
}
