//! Boundary controllers (Section IV): the PD law of eq. (15), with and without the
//! feedforward `τ_d` of eq. (11), a PID that carries its integral as a continuous state,
//! and wrappers for torque saturation and sampling.

mod equilibrium;
mod gains;
mod pd;
mod pid;
mod wrappers;

pub use equilibrium::static_equilibrium;
pub use gains::Gains;
pub(crate) use pd::pd_torque;
pub use pd::{Pd, PdFeedforward};
pub use pid::Pid;
pub use wrappers::{Sampled, Saturated};

use std::borrow::Cow;

use nalgebra::Vector2;

use crate::error::Result;
use crate::model::Arm;

/// A boundary control law `τ(t, κ, κ̇, z)` producing one torque 2-vector per segment
/// (eq. 7). Only boundary quantities enter: the terminal curvature of each segment, its
/// rate, and the law's own states `z`.
///
/// # Continuous states: the closed loop's one extension point
///
/// A law may carry `m = `[`Controller::state_dim`] continuous states `z` (a PID's
/// integral, an observer, the lag of the motors that apply the torque). The closed loop
/// then integrates the state `(κ, κ̇, z)` of length `4N + m`: `z` starts at
/// [`Controller::initial_state`] and follows [`Controller::state_derivative`], and
/// [`Controller::torque`] reads it. This is the only way extra states enter the loop, so
/// they run through the same integrator, step-size control and output grid as the arm.
/// The torque cannot be evaluated without the states: every caller passes `z`, and the
/// places that have none to pass (the static equilibrium solver, the emulated rig's
/// digital law) refuse a law with states with [`Error::Unsupported`](crate::Error::Unsupported).
///
/// # Sampled laws
///
/// A discrete-time law returns a [`Controller::sample_period`] `T`; the simulation then
/// calls [`Controller::sample`] at `t0, t0 + T, t0 + 2T, …` with the true state, and the
/// law updates what it holds there (the command of a zero-order hold, filters, sensor
/// models). Between samples the simulation integrates with the law's
/// [`Controller::torque`] (which returns the held command, or a function of it and `z`),
/// restarting the integrator at each sample instant because the right-hand side jumps
/// there.
///
/// # Torques that jump in time
///
/// A continuous-time law whose torque jumps at known instants (a PRBS test signal, see
/// [`Excited`](crate::identify::Excited)) returns a [`Controller::switch_period`] `P`:
/// the simulation then restarts its integrator at `t0, t0 + P, …` and calls
/// [`Controller::switch`] there, so that no step straddles a jump and every evaluation
/// inside an interval, its end included, sees the value that holds on it. The law stays
/// continuous in the state: unlike a sample, a switch sees no state.
pub trait Controller: Send + Sync {
    /// Writes the torques `τ` (length `2N`, layout `[τ_θ1, τ_q1, …]`) for curvatures
    /// `kappa` and rates `dkappa` (same layout) and the law's states `state` (length
    /// [`Controller::state_dim`], empty for a law without states) at time `t`. Must not
    /// allocate.
    fn torque(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], tau: &mut [f64]);

    /// The number `m` of continuous states the law carries (0, the default, for a static
    /// law). It may depend on the arm the law was built for, never on time.
    fn state_dim(&self) -> usize {
        0
    }

    /// Writes the states at the start of a run from the initial arm state. The default is
    /// zero (an empty integral, motors at rest).
    fn initial_state(&self, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
        let _ = (kappa, dkappa);
        state.fill(0.0);
    }

    /// Writes `ż` (length [`Controller::state_dim`]) at `(t, κ, κ̇, z)`. Must not allocate.
    /// The default, for a law without states, writes nothing.
    fn state_derivative(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], dstate: &mut [f64]) {
        let _ = (t, kappa, dkappa, state, dstate);
    }

    /// The sampling period `T` of a discrete-time law, `None` (the default) for a
    /// continuous one.
    fn sample_period(&self) -> Option<f64> {
        None
    }

    /// Called at each sample instant of a discrete-time law with the true state; updates
    /// what the law holds until the next sample. It may also reset the continuous states
    /// (`state`). Only called when [`Controller::sample_period`] is `Some`; the default
    /// does nothing.
    fn sample(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
        let _ = (t, kappa, dkappa, state);
    }

    /// The period `P` of the instants at which a continuous-time law's torque jumps in
    /// time, `None` (the default) for a torque continuous in time. Only asked of a law
    /// whose [`Controller::sample_period`] is `None` (a sampled law's own instants govern).
    fn switch_period(&self) -> Option<f64> {
        None
    }

    /// Called at each switch instant `t` (see [`Controller::switch_period`]) before the
    /// interval that starts there: the law fixes what holds until the next one. Only
    /// called when [`Controller::switch_period`] is `Some`; the default does nothing.
    fn switch(&mut self, t: f64) {
        let _ = t;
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
    /// [`Controller::torque`] writes, and have no states. Wrappers that change the law
    /// (saturation, sampling) return `None`.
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
    /// `inner` plus a bounded test torque, `|s_j(t)| ≤ amplitude` per component
    /// ([`Excited`](crate::identify::Excited)): an identification experiment. The loop
    /// certificates refuse it; the idealised checks report the PD law as violated.
    Excited {
        /// The law the test torque is added to.
        inner: Box<LawDescription<'a>>,
        /// The test torque's amplitude, N·m.
        amplitude: f64,
    },
    /// A law the certifier cannot see into, with the reason.
    Unsupported(Cow<'a, str>),
}

/// `τ_k = −k1_k (κ_k − κ_d,k) − k2_k κ̇_k`, plus `τ_d,k` when there is a feedforward, for
/// every component `k` (the PD of eq. 15 with `K1 = diag(k_1θ^i, k_1q^i)`,
/// `K2 = diag(k_2θ^i, k_2q^i)`; with eq. 11's `τ_d`, eq. 12). Returned by
/// [`Controller::linear_law`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearLaw<'a> {
    /// The gains `K1`, `K2`, one per component.
    pub gains: &'a Gains,
    /// `κ_d` in the state layout (length `2N`).
    pub target: &'a [f64],
    /// `τ_d` in the torque layout (length `2N`), if the law has a feedforward.
    pub feedforward: Option<&'a [f64]>,
}

impl LinearLaw<'_> {
    /// Component `k`'s torque at curvature `kappa` and rate `dkappa`: the PD part
    /// (the formula of [`Pd`]) plus `τ_d,k` when there is a feedforward.
    pub fn torque(&self, k: usize, kappa: f64, dkappa: f64) -> f64 {
        let pd = pd_torque(self.gains.k1()[k], self.gains.k2()[k], kappa, self.target[k], dkappa);
        self.feedforward.map_or(pd, |f| pd + f[k])
    }

    /// The torques at several states: row `j` of `tau` (rows of the law's length `m`)
    /// from row `j` of `states` (rows of `dim ≥ 2m` values: `κ`, then `κ̇`, then anything),
    /// as many rows as both hold, each what the law's [`Controller::torque`] writes at
    /// that state, bit for bit. (Up to a NaN's sign and payload: when the PD part and the
    /// feedforward are both NaN, which of the two the sum passes on is not fixed, since
    /// the compiler may swap the operands of an addition and Rust leaves NaN payloads
    /// unspecified, in the scalar code too. A validated law's feedforward is finite.)
    ///
    /// Components go [`TORQUE_LANES`] at a time through every row, their gains, targets
    /// and feedforward held in registers, under the widest instruction set the CPU has
    /// (each lane the same operations as [`torque`](LinearLaw::torque), nothing fused);
    /// the components past the last whole group one by one.
    pub(crate) fn write_torques(&self, states: &[f64], dim: usize, tau: &mut [f64]) {
        pulp::Arch::new().dispatch(Torques { law: self, states, dim, tau });
    }

    /// Where a rest-point search on `arm` starts: `κ_d` with a feedforward; without one, the
    /// literal law's linear offset equilibrium `c*k1 κ_d / (EI* + c*k1)` per component
    /// (exact when h = 0, [theory §3](crate::theory#3-control)).
    pub(crate) fn rest_guess(&self, arm: &Arm) -> Vec<Vector2<f64>> {
        let component = |k: usize| {
            let s = &arm.segments()[k / 2];
            let k1 = self.gains.k1()[k];
            let stiff = s.closed_loop_stiffness(k1);
            let scale = match self.feedforward {
                Some(_) => 1.0,
                None if stiff != 0.0 => s.input_gain() * k1 / stiff,
                None => 1.0,
            };
            self.target[k] * scale
        };
        (0..arm.n_segments()).map(|i| Vector2::new(component(2 * i), component(2 * i + 1))).collect()
    }
}

/// How many components [`LinearLaw::write_torques`] evaluates side by side.
const TORQUE_LANES: usize = 4;

/// The arguments of [`LinearLaw::write_torques`], to run it under [`pulp`]'s dispatch.
struct Torques<'l, 'a> {
    law: &'l LinearLaw<'a>,
    states: &'l [f64],
    dim: usize,
    tau: &'l mut [f64],
}

impl pulp::WithSimd for Torques<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Torques { law, states, dim, tau } = self;
        let m = law.target.len();
        let rows = tau.len().checked_div(m).unwrap_or(0).min(states.len().checked_div(dim).unwrap_or(0));
        if rows == 0 {
            return;
        }
        let (states, tau) = (&states[..rows * dim], &mut tau[..rows * m]);
        let (k1, k2, target) = (&law.gains.k1()[..m], &law.gains.k2()[..m], law.target);
        let whole = m - m % TORQUE_LANES;
        for lo in (0..whole).step_by(TORQUE_LANES) {
            let group = |v: &[f64]| -> [f64; TORQUE_LANES] { std::array::from_fn(|i| v[lo + i]) };
            let (a, b, c) = (group(k1), group(k2), group(target));
            let rows = states.chunks_exact(dim).zip(tau.chunks_exact_mut(m));
            let pd = |y: &[f64]| -> [f64; TORQUE_LANES] {
                std::array::from_fn(|i| pd_torque(a[i], b[i], y[lo + i], c[i], y[m + lo + i]))
            };
            match law.feedforward {
                Some(f) => {
                    let f = group(f);
                    for (y, t) in rows {
                        let pd = pd(y);
                        t[lo..lo + TORQUE_LANES]
                            .copy_from_slice(&std::array::from_fn::<_, TORQUE_LANES, _>(|i| pd[i] + f[i]));
                    }
                }
                None => rows.for_each(|(y, t)| t[lo..lo + TORQUE_LANES].copy_from_slice(&pd(y))),
            }
        }
        for (y, t) in states.chunks_exact(dim).zip(tau.chunks_exact_mut(m)) {
            for k in whole..m {
                t[k] = law.torque(k, y[k], y[m + k]);
            }
        }
    }
}
