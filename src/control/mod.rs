//! Boundary controllers (Section IV): the PD law of eq. (15), with and without the
//! feedforward `τ_d` of eq. (11), and wrappers for torque saturation and sampling.

mod equilibrium;
mod pd;
mod wrappers;

pub use equilibrium::static_equilibrium;
pub(crate) use pd::pd_torque;
pub use pd::{Pd, PdFeedforward};
pub use wrappers::{Sampled, Saturated};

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
