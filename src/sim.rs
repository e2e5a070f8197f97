//! The closed loop as an ODE, and the [`Simulation`] builder that owns the time loop.

use std::ops::ControlFlow;

use crate::control::{Controller, LinearLaw, pd_torque};
use crate::error::{Error, IntegrationError, Result, require_finite, require_positive};
use crate::integrate::{Block, ExplicitRk, Integrator, OdeSystem, PairLocal};
use crate::model::{Arm, ArmState, Componentwise, HModel, SIN_BLOCK, Segment, sin_block, sin_each};
use crate::observe::{Observer, Sample, Samples, TrajectoryRecorder};
use crate::trajectory::Trajectory;

/// The closed loop `I_p κ̈ + b κ̇ + EI* κ − (2/l) h(κ, κ̇) = c* τ` (eq. 2) as a first-order
/// system, with `τ` from a controller. The state is `(κ, κ̇, z)`: the layout of [`Arm`]
/// followed by the controller's continuous states `z` (`ż` from
/// [`Controller::state_derivative`]; none for a static law), the one way extra states
/// enter the loop.
pub struct ClosedLoop<'a> {
    arm: &'a Arm,
    h: &'a dyn HModel,
    controller: Law<'a>,
    /// `m`, the number of controller states.
    n_states: usize,
    h_buf: Vec<f64>,
    tau: Vec<f64>,
    /// The segments whose eq. (2) the right-hand side evaluates; one entry when every
    /// segment is the same, so the uniform loop needs no per-segment loads.
    coef: Vec<Segment>,
    /// The controller's linear law, when it is a continuous one without states: the
    /// torque at an output sample is then evaluated here, without a dynamic call.
    law: Option<LinearLaw<'a>>,
    /// Set when the h-model is componentwise and the controller a linear law: the
    /// right-hand side is then one pass over the components.
    fused: Option<Fused<'a>>,
    /// The linear part of eq. (2) under the linear PD law (or, with a held torque, the
    /// open-loop plant), one block per component or one shared; `None` for a controller
    /// without a linear law.
    linear: Option<Vec<Block>>,
}

/// The controller as the closed loop holds it: shared for a continuous law, exclusive for
/// a sampled one, which the simulation updates at every sample instant, or a switched one
/// ([`Controller::switch_period`]), which it switches at every switch instant.
enum Law<'a> {
    Shared(&'a dyn Controller),
    Exclusive(&'a mut dyn Controller),
}

impl Law<'_> {
    fn get(&self) -> &dyn Controller {
        match self {
            Law::Shared(c) => *c,
            Law::Exclusive(c) => &**c,
        }
    }
}

/// What the fused right-hand side needs besides the segment coefficients: the
/// componentwise h and the linear control law.
#[derive(Debug, Clone, Copy)]
struct Fused<'a> {
    h: Componentwise,
    law: LinearLaw<'a>,
    /// The law's `(k1, k2)` when every component shares them: the right-hand side then
    /// holds them in registers instead of loading them per component.
    uniform: Option<(f64, f64)>,
}

impl<'a> ClosedLoop<'a> {
    /// The loop closed by the continuous-time law `controller`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] if `h` or `controller` do not fit `arm`;
    /// [`Error::Unsupported`] for a discrete-time law (it needs the sample clock of a
    /// [`Simulation`]).
    pub fn new(arm: &'a Arm, h: &'a dyn HModel, controller: &'a dyn Controller) -> Result<Self> {
        h.check(arm)?;
        controller.check(arm)?;
        if controller.sample_period().is_some() {
            return Err(Error::Unsupported("a sampled law in a ClosedLoop: run it through a Simulation".into()));
        }
        Ok(Self::build(arm, h, Law::Shared(controller)))
    }

    fn build(arm: &'a Arm, h: &'a dyn HModel, controller: Law<'a>) -> Self {
        let n2 = 2 * arm.n_segments();
        let coef = if arm.is_uniform() { vec![arm.segments()[0]] } else { arm.segments().to_vec() };
        let n_states = controller.get().state_dim();
        let fits = |law: &LinearLaw<'_>| {
            law.target.len() == n2 && law.gains.k1().len() == n2 && law.feedforward.is_none_or(|f| f.len() == n2)
        };
        let law = match &controller {
            Law::Shared(c) if n_states == 0 => c.linear_law().filter(fits),
            _ => None,
        };
        let fused = law.zip(h.componentwise()).map(|(law, h)| Fused { h, law, uniform: law.gains.as_uniform() });
        // The linear part: the law's gains for a linear law; none (a torque held between
        // samples) for a sampled law; unknown with controller states, or for a law
        // switched in time (its feedback is not a known linear law).
        let gains = match &controller {
            _ if n_states > 0 => None,
            Law::Shared(c) => c.linear_law().filter(fits).map(|law| (law.gains.k1(), law.gains.k2())),
            Law::Exclusive(c) if c.sample_period().is_some() => Some((&[][..], &[][..])),
            Law::Exclusive(_) => None,
        };
        let linear = gains.map(|(k1, k2)| {
            let gain = |g: &[f64], k: usize| g.get(k).copied().unwrap_or(0.0);
            let block = |k: usize| arm.segments()[k / 2].linear_block(gain(k1, k), gain(k2, k));
            // One shared block when every component's is the same by construction.
            let shared = coef.len() == 1 && [k1, k2].iter().all(|g| g.iter().all(|&v| v == gain(g, 0)));
            (0..if shared { 1 } else { n2 }).map(block).collect::<Vec<_>>()
        });
        ClosedLoop { arm, h, controller, n_states, h_buf: vec![0.0; n2], tau: vec![0.0; n2], coef, law, fused, linear }
    }

    /// The initial state `(κ, κ̇, z)` of the loop from the arm's: the controller's states
    /// from [`Controller::initial_state`].
    pub fn initial_state(&self, arm_state: &ArmState) -> Vec<f64> {
        let n2 = self.tau.len();
        let mut y = arm_state.as_slice().to_vec();
        y.resize(2 * n2 + self.n_states, 0.0);
        let (x, z) = y.split_at_mut(2 * n2);
        self.controller.get().initial_state(&x[..n2], &x[n2..], z);
        y
    }

    /// The torque applied at `(t, y)`, written into `tau`.
    pub fn torque(&self, t: f64, y: &[f64], tau: &mut [f64]) {
        let n2 = self.tau.len();
        self.controller.get().torque(t, &y[..n2], &y[n2..2 * n2], &y[2 * n2..], tau);
    }

    /// [`torque`](ClosedLoop::torque) at each of `times`, from the states `states` (one
    /// row per time) into `tau` (one row of `2N` per time). A linear law is evaluated
    /// here, without a dynamic call per time ([`Controller::linear_law`] computes what
    /// the controller's `torque` does, bit for bit).
    fn torques(&self, times: &[f64], states: &[f64], tau: &mut [f64]) {
        let n2 = self.tau.len();
        let dim = states.len() / times.len().max(1);
        match &self.law {
            Some(law) => {
                // The rows of `times` (as far as both buffers hold them, as the zip below).
                let rows = times.len();
                let states = &states[..(rows * dim).min(states.len())];
                let tau_len = (rows * n2).min(tau.len());
                let tau = &mut tau[..tau_len];
                law.write_torques(states, dim, tau)
            }
            None => {
                let rows = times.iter().zip(states.chunks_exact(dim)).zip(tau.chunks_exact_mut(n2));
                rows.for_each(|((&t, y), tau)| self.torque(t, y, tau))
            }
        }
    }

    /// An instant of the clock: a discrete-time law's sample (the controller updates what
    /// it holds and may reset its states in `y`), or a continuous law's switch (it latches
    /// what holds until the next; see [`Controller::switch_period`]).
    fn instant(&mut self, t: f64, y: &mut [f64]) {
        let n2 = self.tau.len();
        if let Law::Exclusive(c) = &mut self.controller {
            if c.sample_period().is_some() {
                let (x, z) = y.split_at_mut(2 * n2);
                c.sample(t, &x[..n2], &x[n2..], z);
            } else {
                c.switch(t);
            }
        }
    }
}

/// The closed loop under a linear law and a componentwise h in one pass (every
/// evaluation of fig5-bench and of Monte Carlo studies): per component, h, then τ, then
/// eq. (2), with exactly the operations and order of the general path (including the
/// addition of h to the zero its buffer starts at) and the same sine choices (one per block of
/// [`SIN_BLOCK`] components, one per component in the tail), so results agree bit for bit.
/// `seg(k)` gives the coefficients of component `k`'s segment (one entry for a uniform arm).
/// The general path makes five passes over buffers of length `2N` and three dynamic calls.
/// It runs under the widest instruction set the CPU has ([`FusedPass`]: AVX2 lanes of 4
/// where there are, bit-identical to the baseline build since nothing is fused into FMA).
#[inline(always)]
fn fused_rhs<'c>(
    seg: impl Fn(usize) -> &'c Segment,
    gain: impl Fn(usize) -> (f64, f64),
    f: &Fused<'_>,
    y: &[f64],
    dy: &mut [f64],
    pairs: std::ops::Range<usize>,
) {
    const B: usize = SIN_BLOCK;
    const Q: usize = SIN_BLOCK / 2;
    /// Components `i .. i + M` of the range that starts at component `k0`: h, τ, then eq.
    /// (2), lane by lane as arrays, so that the compiler vectorises them (one component at
    /// a time with its own bounds checks, they stayed scalar). The sine takes one choice
    /// for all `M` lanes (`sin_block`, a whole block of [`SIN_BLOCK`]), or one per lane
    /// (`each`, the tail, as `SineViscous` chooses for the tail of its blocks). The slices
    /// are the range's `κ`, `κ̇`, target and `τ_d`, and its `κ̇` and `κ̈` rates.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn lanes<'c, const M: usize>(
        seg: &impl Fn(usize) -> &'c Segment,
        gain: &impl Fn(usize) -> (f64, f64),
        f: &Fused<'_>,
        (k0, i): (usize, usize),
        each: bool,
        [x, v, target]: [&[f64]; 3],
        tau_d: Option<&[f64]>,
        [dx, dv]: [&mut [f64]; 2],
    ) {
        let (k, r) = (k0 + i, i..i + M);
        let load = |s: &[f64]| -> [f64; M] { std::array::from_fn(|j| s[j]) };
        let (x, v, target) = (load(&x[r.clone()]), load(&v[r.clone()]), load(&target[r.clone()]));
        let h: [f64; M] = match f.h {
            Componentwise::Zero => [0.0; M],
            Componentwise::SineViscous { a, mu } => {
                let arg: [f64; M] = std::array::from_fn(|j| seg(k + j).length() * x[j]);
                let s = if each { sin_each(&arg) } else { sin_block(&arg) };
                // Added to 0, as the general path adds it to its zeroed h buffer: the same
                // value, except that an h of −0 becomes +0 there too.
                std::array::from_fn(|j| 0.0 + (a * s[j] + mu * v[j]))
            }
        };
        let pd: [f64; M] = std::array::from_fn(|j| {
            let (k1, k2) = gain(k + j);
            pd_torque(k1, k2, x[j], target[j], v[j])
        });
        // τ = PD + τ_d, or the PD part alone (not `+ 0`, which would turn −0 into +0).
        let tau = match tau_d {
            Some(t) => {
                let t = load(&t[r.clone()]);
                std::array::from_fn(|j| pd[j] + t[j])
            }
            None => pd,
        };
        let acc: [f64; M] = std::array::from_fn(|j| seg(k + j).acceleration(x[j], v[j], h[j], tau[j]));
        dx[r.clone()].copy_from_slice(&v);
        dv[r].copy_from_slice(&acc);
    }
    // Components `k0..k0 + m`, `k0` a multiple of `B` (so the blocks fall where they fall
    // for the whole vector); only the last range has a tail: a group of Q, then one by one.
    let law = &f.law;
    let n2 = law.target.len();
    let (k0, m) = (pairs.start, pairs.len());
    let (kappa, dkappa) = y.split_at(n2);
    let (dpos, dvel) = dy.split_at_mut(n2);
    let (kappa, dkappa) = (&kappa[pairs.clone()], &dkappa[pairs.clone()]);
    let (dpos, dvel) = (&mut dpos[pairs.clone()], &mut dvel[pairs.clone()]);
    let target = &law.target[pairs.clone()];
    let tau_d = law.feedforward.map(|t| &t[pairs]);
    let (blocks, group) = (m / B * B, (m % B) / Q * Q);
    let inputs = [kappa, dkappa, target];
    for i in (0..blocks).step_by(B) {
        lanes::<B>(&seg, &gain, f, (k0, i), false, inputs, tau_d, [&mut *dpos, &mut *dvel]);
    }
    if group > 0 {
        lanes::<Q>(&seg, &gain, f, (k0, blocks), true, inputs, tau_d, [&mut *dpos, &mut *dvel]);
    }
    for i in blocks + group..m {
        lanes::<1>(&seg, &gain, f, (k0, i), true, inputs, tau_d, [&mut *dpos, &mut *dvel]);
    }
}

/// The arguments of the fused pass, to run it under the widest instruction set the CPU
/// has, detected at run time (as the explicit methods' stage kernels): pulp compiles the
/// inlined `with_simd` inside a function with those target features, so the pass's lane
/// arrays map onto AVX2 vectors. Same operations in the same order, never contracted into
/// FMA, so the same bits (`fused_pass_gives_the_same_bits_on_every_instruction_set`).
struct FusedPass<'a, 'f> {
    coef: &'a [Segment],
    f: &'a Fused<'f>,
    y: &'a [f64],
    dy: &'a mut [f64],
    pairs: std::ops::Range<usize>,
}

impl pulp::WithSimd for FusedPass<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let FusedPass { coef, f, y, dy, pairs } = self;
        let per_component = |k: usize| (f.law.gains.k1()[k], f.law.gains.k2()[k]);
        match (coef, f.uniform) {
            ([c], Some(g)) => fused_rhs(|_| c, |_| g, f, y, dy, pairs),
            (coef, Some(g)) => fused_rhs(|k| &coef[k / 2], |_| g, f, y, dy, pairs),
            ([c], None) => fused_rhs(|_| c, per_component, f, y, dy, pairs),
            (coef, None) => fused_rhs(|k| &coef[k / 2], per_component, f, y, dy, pairs),
        }
    }
}

/// Components per block when an explicit method steps the fused loop block by block
/// ([`PairLocal`]): a multiple of [`SIN_BLOCK`], so the blocks of the sine kernel fall where
/// they fall for the whole vector, and small enough that a block's stages (2 × 256 doubles
/// each, about 100 KB for Dormand–Prince's working set) stay in the 2 MiB L2.
const PAIR_BLOCK: usize = 32 * SIN_BLOCK;

impl ClosedLoop<'_> {
    /// Whether the loop is local to pairs: the fused pass, with no controller states.
    fn is_pair_local(&self) -> bool {
        self.fused.is_some() && self.n_states == 0
    }

    /// The fused pass over components `pairs` (whole [`PAIR_BLOCK`]s, the last one possibly
    /// ending at `n2`). Gains are held in registers when uniform (every paper
    /// scenario), loaded per component otherwise; the arithmetic is the same.
    #[inline(always)]
    fn fused_pairs(&self, y: &[f64], dy: &mut [f64], pairs: std::ops::Range<usize>) {
        let Some(f) = &self.fused else { return };
        pulp::Arch::new().dispatch(FusedPass { coef: &self.coef, f, y, dy, pairs });
    }
}

/// Local to pairs under a linear law and a componentwise h without controller states (the
/// fused pass, which [`OdeSystem::pair_local`] offers), in blocks of 256 components.
impl PairLocal for ClosedLoop<'_> {
    fn block(&self) -> usize {
        PAIR_BLOCK
    }

    /// The fused pass over `pairs`; a loop without it (which `pair_local` does not offer)
    /// evaluates every pair.
    fn rhs_pairs(&mut self, t: f64, y: &[f64], dy: &mut [f64], pairs: std::ops::Range<usize>) {
        if self.is_pair_local() {
            self.fused_pairs(y, dy, pairs);
        } else {
            self.rhs(t, y, dy);
        }
    }
}

impl OdeSystem for ClosedLoop<'_> {
    fn dim(&self) -> usize {
        2 * self.tau.len() + self.n_states
    }

    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) {
        let n2 = self.tau.len();
        if self.fused.is_some() {
            self.fused_pairs(y, dy, 0..n2);
            return;
        }
        let (kappa, rest) = y.split_at(n2);
        let (dkappa, z) = rest.split_at(n2);
        self.h_buf.fill(0.0);
        self.h.accumulate(self.arm, kappa, dkappa, &mut self.h_buf);
        let controller = self.controller.get();
        controller.torque(t, kappa, dkappa, z, &mut self.tau);
        let (dpos, rest) = dy.split_at_mut(n2);
        let (dvel, dz) = rest.split_at_mut(n2);
        if self.n_states > 0 {
            controller.state_derivative(t, kappa, dkappa, z, dz);
        }
        dpos.copy_from_slice(dkappa);
        let (tau, hb, kappa, dkappa) = (&self.tau[..n2], &self.h_buf[..n2], &kappa[..n2], &dkappa[..n2]);
        if let [c] = self.coef[..] {
            // Uniform arm: one flat loop over all components, free of per-segment loads
            // and bounds checks, which the compiler vectorises.
            let dvel = &mut dvel[..n2];
            for k in 0..n2 {
                dvel[k] = c.acceleration(kappa[k], dkappa[k], hb[k], tau[k]);
            }
        } else {
            let rows = dvel.chunks_exact_mut(2).zip(tau.chunks_exact(2)).zip(hb.chunks_exact(2));
            let rows = rows.zip(dkappa.chunks_exact(2)).zip(kappa.chunks_exact(2)).zip(&self.coef);
            for (((((dv, t), hh), dk), k), c) in rows {
                for j in 0..2 {
                    dv[j] = c.acceleration(k[j], dk[j], hh[j], t[j]);
                }
            }
        }
    }

    fn second_order_split(&self) -> Option<usize> {
        // Controller states make the system more than `κ̇ = v, v̇ = f`.
        (self.n_states == 0).then_some(self.tau.len())
    }

    /// The 2×2 blocks of eq. (2) with the linear PD law (15) on each pair `(κ_k, κ̇_k)`:
    /// `[[0, 1], [−(EI* + c*k1_k)/I_p, −(b + c*k2_k)/I_p]]` (one block for a uniform arm
    /// under uniform gains); the
    /// open-loop plant's with a held torque. The h-term, the feedforward and the target
    /// stay in the remainder. `None` when the controller has no linear law.
    fn linear_part(&self) -> Option<&[Block]> {
        self.linear.as_deref()
    }

    /// Local to pairs under a linear law and a componentwise h with no controller states
    /// (the fused pass), in blocks of 256 components.
    fn pair_local(&mut self) -> Option<&mut dyn PairLocal> {
        self.is_pair_local().then_some(self as &mut dyn PairLocal)
    }

    /// With a componentwise h, the Jacobian is block diagonal: the linear part plus
    /// `(2/(l I_p))·[∂h/∂κ, ∂h/∂κ̇]` in the second row of each block.
    fn jacobian_blocks(&mut self, _t: f64, y: &[f64], jac: &mut [Block]) -> bool {
        let (Some(linear), Some(h)) = (&self.linear, self.h.componentwise()) else { return false };
        let n2 = self.tau.len();
        let segments = self.arm.segments();
        for (k, j) in jac.iter_mut().enumerate().take(n2) {
            let s = &segments[k / 2];
            let b = linear[if linear.len() == 1 { 0 } else { k }];
            let (dh_dkappa, dh_ddkappa) = h.partials(s.length(), y[k], y[n2 + k]);
            let g = s.h_gain();
            *j = [b[0], [b[1][0] + g * dh_dkappa, b[1][1] + g * dh_ddkappa]];
        }
        true
    }
}

/// Most output samples a run may record (`(t_end − t0)/output_interval`), and most samples
/// a discrete-time controller may take.
pub const MAX_SAMPLES: f64 = 1e8;

/// How a run ended. A run that fails part-way is a value, not an error: the samples
/// recorded before the failure are as valid as those of a complete run, and the caller
/// decides what a failure means (the CLI writes them and exits with its own code).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// The run reached `t_end`.
    Completed,
    /// The integrator failed part-way: where and why.
    Diverged(IntegrationError),
    /// An observer stopped the run ([`Observer::on_step`]) at time `t`.
    Interrupted {
        /// The time reached: every output time before `t` was recorded.
        t: f64,
    },
}

impl Outcome {
    /// `true` for [`Outcome::Completed`].
    pub fn is_completed(&self) -> bool {
        matches!(self, Outcome::Completed)
    }
}

/// What [`Simulation::run`] returns: the samples recorded and how the run ended. A
/// diverged or interrupted run keeps every sample recorded before it stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// The output samples, with the integrator's work counters.
    pub trajectory: Trajectory,
    /// How the run ended.
    pub outcome: Outcome,
}

impl Run {
    /// The trajectory of a completed run.
    ///
    /// # Errors
    /// [`Error::Diverged`] or [`Error::Interrupted`] (dropping the partial trajectory) if
    /// the run did not complete.
    pub fn completed(self) -> Result<Trajectory> {
        match self.outcome {
            Outcome::Completed => Ok(self.trajectory),
            Outcome::Diverged(e) => Err(Error::Diverged(e)),
            Outcome::Interrupted { t } => Err(Error::Interrupted { t }),
        }
    }
}

/// A closed-loop run: arm, h-model, controller, integrator, time span and output sampling.
/// Owns the time loop and streams samples to observers; [`Simulation::run`] returns the
/// [`Trajectory`] and the [`Outcome`] as a [`Run`].
///
/// Defaults: adaptive Dormand–Prince at [`Tolerance::DEFAULT`](crate::integrate::Tolerance::DEFAULT); `t ∈ [0, 10]`;
/// output every 0.01 s (samples at `t0, t0 + Δ, …` and at `t_end`); the vertical arm at rest.
///
/// ```
/// use flexarm::prelude::*;
/// let arm = Arm::paper(2)?;
/// let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
/// let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target)?;
/// let traj = Simulation::new(&arm, &NoH, &mut pd).time_span(0.0, 10.0).run()?.completed()?;
/// assert!((traj.kappa(traj.len() - 1, 0) - target[0]).norm() < 1e-6);
/// # Ok::<(), flexarm::Error>(())
/// ```
pub struct Simulation<'a> {
    arm: &'a Arm,
    h: &'a dyn HModel,
    controller: &'a mut dyn Controller,
    /// `None`: the default, built only when the run starts (a Monte Carlo run that sets its
    /// own would otherwise build and drop one for nothing).
    integrator: Option<Box<dyn Integrator + 'a>>,
    t0: f64,
    t_end: f64,
    output_interval: f64,
    initial: Option<ArmState>,
    observers: Vec<&'a mut dyn Observer>,
    /// Whether the returned trajectory holds the samples.
    record: bool,
}

impl<'a> Simulation<'a> {
    /// A run of `arm` with nonlinear term `h` under `controller`, with the defaults above.
    pub fn new(arm: &'a Arm, h: &'a dyn HModel, controller: &'a mut dyn Controller) -> Self {
        Simulation {
            arm,
            h,
            controller,
            integrator: None,
            t0: 0.0,
            t_end: 10.0,
            output_interval: 0.01,
            initial: None,
            observers: Vec::new(),
            record: true,
        }
    }

    /// The integrator to use.
    pub fn integrator(mut self, integrator: impl Integrator + 'a) -> Self {
        self.integrator = Some(Box::new(integrator));
        self
    }

    /// The integrator to use, already boxed (e.g. chosen at run time).
    pub fn boxed_integrator(mut self, integrator: Box<dyn Integrator + 'a>) -> Self {
        self.integrator = Some(integrator);
        self
    }

    /// Integrate over `[t0, t_end]`.
    pub fn time_span(mut self, t0: f64, t_end: f64) -> Self {
        self.t0 = t0;
        self.t_end = t_end;
        self
    }

    /// Spacing of output samples.
    pub fn output_interval(mut self, dt: f64) -> Self {
        self.output_interval = dt;
        self
    }

    /// Initial state (default: vertical, at rest).
    pub fn initial_state(mut self, state: ArmState) -> Self {
        self.initial = Some(state);
        self
    }

    /// Streams every sample to `observer` as well; it may stop the run
    /// ([`Observer::on_step`]).
    pub fn observe(mut self, observer: &'a mut dyn Observer) -> Self {
        self.observers.push(observer);
        self
    }

    /// Keeps no samples: the returned trajectory is empty but for the work counters, and
    /// the observers alone see the samples. For a caller that reduces the samples as they
    /// stream (a Monte Carlo row), storing them is most of a short run's cost.
    pub fn without_recording(mut self) -> Self {
        self.record = false;
        self
    }

    /// Validates the set-up and runs it.
    ///
    /// # Errors
    /// - [`Error::InvalidParameter`] for a non-finite `t0`, `t_end ≤ t0`, a non-positive
    ///   `output_interval`, more than [`MAX_SAMPLES`] samples, or a non-finite initial state;
    /// - [`Error::DimensionMismatch`] if the initial state, `h` or the controller do not fit
    ///   the arm;
    ///
    /// A run that fails part-way or is stopped by an observer is not an error: see
    /// [`Run::outcome`].
    pub fn run(self) -> Result<Run> {
        let Simulation { arm, h, controller, integrator, t0, t_end, output_interval, initial, mut observers, record } =
            self;
        require_finite("t0", t0)?;
        if !(t_end.is_finite() && t_end > t0) {
            return Err(Error::invalid("t_end", t_end, format!("must be finite and > t0 = {t0}")));
        }
        require_positive("output_interval", output_interval)?;
        let span = t_end - t0;
        if span / output_interval > MAX_SAMPLES {
            return Err(Error::invalid(
                "output_interval",
                output_interval,
                format!("gives more than {MAX_SAMPLES:e} samples over {span} s"),
            ));
        }
        let initial = initial.unwrap_or_else(|| ArmState::at_rest(arm.n_segments()));
        let x0 = initial.as_slice();
        if x0.len() != arm.state_dim() {
            return Err(Error::DimensionMismatch {
                field: "initial".into(),
                expected: arm.state_dim(),
                found: x0.len(),
            });
        }
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(format!("initial[{i}]"), x0[i], "must be finite"));
        }
        h.check(arm)?;
        controller.check(arm)?;
        // The instants where the right-hand side jumps: a sampled law's samples, else a
        // continuous law's switches.
        let instants = match (controller.sample_period(), controller.switch_period()) {
            (Some(p), _) => Some(("sample_period", "controller samples", p)),
            (None, Some(p)) => Some(("switch_period", "torque switches", p)),
            (None, None) => None,
        };
        let period = match instants {
            Some((field, what, p)) => {
                require_positive(field, p)?;
                if span / p > MAX_SAMPLES {
                    return Err(Error::invalid(
                        field,
                        p,
                        format!("gives more than {MAX_SAMPLES:e} {what} over {span} s"),
                    ));
                }
                Some(p)
            }
            None => None,
        };

        // Valid tolerances: the default cannot fail.
        let mut integrator = integrator.unwrap_or_else(|| Box::new(ExplicitRk::default()));
        let mut recorder = TrajectoryRecorder::new();
        recorder.on_start(arm, t0);
        for o in observers.iter_mut() {
            o.on_start(arm, t0);
        }
        let grid = Grid::new(t0, t_end, output_interval);
        let mut run = Driver {
            arm,
            integrator: &mut *integrator,
            sinks: Sinks { recorder, record, observers },
            grid,
            next_out: 0,
            times: [0.0; OUTPUT_CHUNK],
            states: Vec::new(),
            torques: Vec::new(),
        };
        // A continuous law is shared for the whole run (and may take the fused path); a
        // sampled one is updated at every sample instant, a switched one at every switch.
        let (law, clock) = match period {
            None => (Law::Shared(&*controller), None),
            Some(p) => (Law::Exclusive(controller), Some(SampleClock::new(t0, p, t_end))),
        };
        let mut sys = ClosedLoop::build(arm, h, law);
        let y0 = sys.initial_state(&initial);
        let outcome = run.drive(&mut sys, y0, clock.as_ref());
        let outcome = match outcome {
            Ok(ControlFlow::Continue(())) => Outcome::Completed,
            Ok(ControlFlow::Break(())) => Outcome::Interrupted { t: run.integrator.t() },
            Err(e) => Outcome::Diverged(e),
        };
        let stats = run.integrator.stats();
        let t_reached = match outcome {
            Outcome::Completed => t_end,
            Outcome::Diverged(e) => e.t,
            Outcome::Interrupted { t } => t,
        };
        run.sinks.recorder.on_finish(t_reached, &stats);
        for o in run.sinks.observers.iter_mut() {
            o.on_finish(t_reached, &stats);
        }
        Ok(Run { trajectory: run.sinks.recorder.into_trajectory(), outcome })
    }
}

/// Output times `t0 + kΔ`, then `t_end` .
struct Grid {
    t0: f64,
    dt: f64,
    t_end: f64,
    count: usize,
}

impl Grid {
    fn new(t0: f64, t_end: f64, dt: f64) -> Self {
        let k_max = ((t_end - t0) / dt * (1.0 + 1e-12)).floor() as usize;
        let count = if t0 + k_max as f64 * dt < t_end - 1e-9 * dt { k_max + 2 } else { k_max + 1 };
        Grid { t0, dt, t_end, count }
    }

    fn time(&self, k: usize) -> Option<f64> {
        (k < self.count).then(|| self.time_within(k))
    }

    /// Writes to `times` the output times from index `first` (below `end`) that lie before
    /// `t_now` and not after `t_limit`, and returns how many. The times increase with the
    /// index, so they are the ones before the first that fails, found from an estimate
    /// and moved to the exact boundary; then they are filled in without a test each (a
    /// float counter gives the bits of `k as f64`: it counts exact integers).
    fn times_inside(&self, first: usize, end: usize, t_limit: f64, t_now: f64, times: &mut [f64]) -> usize {
        let inside = |k: usize| {
            let t = self.time_within(k);
            !(t > t_limit || t >= t_now)
        };
        let estimate = ((t_limit.min(t_now) - self.t0) / self.dt).floor();
        let mut k = if estimate > first as f64 { (estimate as usize).min(end) } else { first };
        while k < end && inside(k) {
            k += 1;
        }
        while k > first && !inside(k - 1) {
            k -= 1;
        }
        let m = k - first;
        let mut index = first as f64;
        for t in &mut times[..m] {
            *t = self.t0 + index * self.dt;
            index += 1.0;
        }
        if k == self.count && m > 0 {
            times[m - 1] = self.t_end;
        }
        m
    }

    /// Output time `k < count`.
    #[inline(always)]
    fn time_within(&self, k: usize) -> f64 {
        // `k as i64 as f64` is `k as f64` for any index (at most [`MAX_SAMPLES`]), in one
        // instruction where the unsigned conversion takes several.
        if k + 1 == self.count { self.t_end } else { self.t0 + k as i64 as f64 * self.dt }
    }

    /// Where a step of an integrator without dense output must end at the latest on its way
    /// to `limit`: output time `k`, unless that lies within `eps` of `limit` (it is emitted
    /// at `limit`; a step asked to cover the sliver between them would underflow).
    fn step_end(&self, k: usize, limit: f64, eps: f64) -> f64 {
        self.time(k).filter(|&t| t < limit - eps).map_or(limit, |t| t.min(limit))
    }
}

/// The sample instants `t0 + kT` of a discrete-time law on `[t0, t_end]`, or the switch
/// instants `t0 + kP` of a switched one (shared with the platform emulation's loop).
/// Instants and output times are both computed as `t0 + k·Δ` and may differ in the last
/// bit where they are meant to be equal; `eps` reconciles them.
struct SampleClock {
    t0: f64,
    period: f64,
    t_end: f64,
    /// Times within this distance of a sample instant count as that instant.
    eps: f64,
}

impl SampleClock {
    fn new(t0: f64, period: f64, t_end: f64) -> Self {
        SampleClock { t0, period, t_end, eps: 1e-9 * period }
    }

    /// Sample instant `k`.
    fn instant(&self, k: u64) -> f64 {
        self.t0 + k as f64 * self.period
    }

    /// Where the interval ending at sample `k` ends: instant `k`, or `t_end` once instant
    /// `k` reaches to within `eps` of it (3·0.3 = 0.8999999999999999 would otherwise leave
    /// a final step of 1e-16 s that no integrator can take).
    fn interval_end(&self, k: u64) -> f64 {
        let t = self.instant(k);
        if t >= self.t_end - self.eps { self.t_end } else { t }
    }

    /// The output times to emit after a step reaching `t` in the interval ending at
    /// `t_next`: every one up to `t`, except those within `eps` of the next sample, which
    /// are emitted after its update.
    fn emit_limit(&self, t: f64, t_next: f64) -> f64 {
        if t_next == self.t_end { t } else { t.min(t_next - self.eps) }
    }
}

/// What a step of the loop reports: go on, or an observer stopped the run.
type Flow = std::result::Result<ControlFlow<()>, IntegrationError>;

struct Driver<'r, 'a> {
    arm: &'a Arm,
    integrator: &'r mut (dyn Integrator + 'a),
    sinks: Sinks<'a>,
    grid: Grid,
    next_out: usize,
    /// Scratch for the output times inside a step that are interpolated together, and
    /// their states: as many rows as fit (see [`OUTPUT_CHUNK`]).
    times: [f64; OUTPUT_CHUNK],
    states: Vec<f64>,
    /// Their torques, `2N` per time.
    torques: Vec<f64>,
}

/// At most this many output times are interpolated together ([`Integrator::interpolate_grid`]):
/// a step of the exponential method spans dozens of them.
const OUTPUT_CHUNK: usize = 64;

/// …and at most this many values of their states (32 KiB), so that a long arm takes them
/// one at a time and its scratch stays in cache.
const OUTPUT_CHUNK_VALUES: usize = 4096;

/// Where the samples go: the recorder (if it records) and the observers.
struct Sinks<'a> {
    recorder: TrajectoryRecorder,
    /// Whether `recorder` takes the samples (it always takes the work counters).
    record: bool,
    observers: Vec<&'a mut dyn Observer>,
}

impl Sinks<'_> {
    fn emit(&mut self, n2: usize, t: f64, y: &[f64], torque: &[f64]) {
        let sample = Sample { t, kappa: &y[..n2], dkappa: &y[n2..2 * n2], controller_state: &y[2 * n2..], torque };
        if self.record {
            self.recorder.on_sample(&sample);
        }
        for o in self.observers.iter_mut() {
            o.on_sample(&sample);
        }
    }

    fn emit_many(&mut self, samples: &Samples<'_>) {
        if self.record {
            self.recorder.on_samples(samples);
        }
        for o in self.observers.iter_mut() {
            o.on_samples(samples);
        }
    }
}

impl Driver<'_, '_> {
    /// Emits every output time `≤ t_limit` inside the last step: those before its end
    /// interpolated together (as many as `states` holds at a time), then any at (or,
    /// within the sample tolerance, just past) its end with the state there.
    fn emit_until(&mut self, sys: &ClosedLoop<'_>, t_limit: f64, y: &mut [f64], tau: &mut [f64]) {
        let t_now = self.integrator.t();
        let (dim, n2) = (y.len(), 2 * self.arm.n_segments());
        // At least one (`drive` sizes `states` for the loop's state): the second loop below
        // gives the step's end state, so every earlier time must be taken by the first.
        let chunk = self.states.len() / dim;
        debug_assert!(chunk > 0, "no room for an output state of {dim} values");
        loop {
            let first = self.next_out;
            let end = self.grid.count.min(first + chunk);
            let m = self.grid.times_inside(first, end, t_limit, t_now, &mut self.times);
            if m == 0 {
                break;
            }
            let (times, states, torques) = (&self.times[..m], &mut self.states[..m * dim], &mut self.torques[..m * n2]);
            self.integrator.interpolate_grid(times, self.grid.dt, states);
            sys.torques(times, states, torques);
            self.sinks.emit_many(&Samples::from_parts(times, states, torques, n2));
            self.next_out += m;
            // Fewer than the chunk held: the next time is past the limits.
            if first + m < end || end == self.grid.count {
                break;
            }
        }
        while let Some(t) = self.grid.time(self.next_out) {
            if t > t_limit {
                break;
            }
            debug_assert!(t >= t_now, "an output time inside the step was left to the step's end");
            y.copy_from_slice(self.integrator.y());
            sys.torque(t, y, tau);
            self.sinks.emit(n2, t, y, tau);
            self.next_out += 1;
        }
    }

    /// Asks every observer whether to go on after a step reaching `t`.
    fn on_step(&mut self, t: f64) -> ControlFlow<()> {
        for o in self.sinks.observers.iter_mut() {
            o.on_step(t)?;
        }
        ControlFlow::Continue(())
    }

    /// Where the next step must end at the latest: `limit`, or the next output time for an
    /// integrator without dense output (see [`Grid::step_end`]).
    fn next_stop(&self, limit: f64, eps: f64) -> f64 {
        if self.integrator.has_dense_output() { limit } else { self.grid.step_end(self.next_out, limit, eps) }
    }

    /// The one time loop. Without a sample clock: one interval `[t0, t_end]`. With one:
    /// at each sample instant the controller samples the state (or, at a switch instant,
    /// switches), and the integrator restarts there because the right-hand side jumps.
    /// Output times within the clock's tolerance of an instant (`t0 + kΔ` and `t0 + jT`
    /// meant to be equal but a few ulps apart, on either side) are emitted at that
    /// instant, after its update, with the state there: never a step of a few ulps to
    /// reach them.
    fn drive(&mut self, sys: &mut ClosedLoop<'_>, mut y: Vec<f64>, clock: Option<&SampleClock>) -> Flow {
        let (t0, t_end) = (self.grid.t0, self.grid.t_end);
        let eps = clock.map_or(0.0, |c| c.eps);
        let mut tau = vec![0.0; self.arm.state_dim() / 2];
        // Room for a chunk of output states of the loop's state (the arm's and the
        // controller's), so that no step allocates.
        let chunk = (OUTPUT_CHUNK_VALUES / y.len().max(1)).clamp(1, OUTPUT_CHUNK);
        self.states = vec![0.0; chunk * y.len()];
        self.torques = vec![0.0; chunk * tau.len()];
        let mut k = 0u64;
        loop {
            let t_sample = clock.map_or(t0, |c| c.instant(k));
            if clock.is_some() {
                sys.instant(t_sample, &mut y);
            }
            self.integrator.init(sys, t_sample, &y)?;
            self.emit_until(sys, t_sample + eps, &mut y, &mut tau);
            k += 1;
            let t_next = clock.map_or(t_end, |c| c.interval_end(k));
            while self.integrator.t() < t_next {
                let stop = self.next_stop(t_next, eps);
                self.integrator.step(sys, stop)?;
                let reached = self.integrator.t();
                let limit = clock.map_or(reached, |c| c.emit_limit(reached, t_next));
                self.emit_until(sys, limit, &mut y, &mut tau);
                if self.on_step(reached).is_break() {
                    return Ok(ControlFlow::Break(()));
                }
            }
            if t_next >= t_end {
                return Ok(ControlFlow::Continue(()));
            }
            y.copy_from_slice(self.integrator.y());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{Gains, Pd, PdFeedforward};
    use crate::model::{NoH, SegmentParams, SineViscous};
    use nalgebra::Vector2;
    use pulp::WithSimd;
    use rand::{Rng, SeedableRng};

    #[test]
    fn times_inside_are_the_grid_times_before_the_first_that_fails_the_limits() {
        // The reference scans the grid time by time, as the driver once did.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let t0 = rng.random_range(-5.0..5.0);
            let dt = 10f64.powf(rng.random_range(-3.0..0.0));
            let grid = Grid::new(t0, t0 + rng.random_range(0.01..3.0), dt);
            let first = rng.random_range(0..grid.count);
            let end = grid.count.min(first + rng.random_range(1..=OUTPUT_CHUNK));
            // Limits on, near and between grid times, and beyond the grid.
            let near = |rng: &mut rand_chacha::ChaCha8Rng| {
                let k = rng.random_range(0..grid.count + 3);
                let t = grid.time(k).unwrap_or_else(|| grid.t_end + dt * (k - grid.count) as f64);
                match rng.random_range(0..3) {
                    0 => t,
                    1 => t + rng.random_range(-1.0..1.0) * dt,
                    _ => f64::from_bits(t.to_bits().wrapping_add(rng.random_range(0..3)).wrapping_sub(1)),
                }
            };
            let (t_limit, t_now) = (near(&mut rng), near(&mut rng));
            let mut expected = Vec::new();
            for k in first..end {
                let t = grid.time(k).unwrap();
                if t > t_limit || t >= t_now {
                    break;
                }
                expected.push(t);
            }
            let mut times = [0.0; OUTPUT_CHUNK];
            let m = grid.times_inside(first, end, t_limit, t_now, &mut times);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&times[..m]), bits(&expected), "t0 {t0}, dt {dt}, first {first}, end {end}");
        }
    }

    #[test]
    fn torques_of_a_linear_law_give_the_bits_of_the_controllers_own_torque() {
        // The output samples' torques are evaluated from the law's `LinearLaw` in one loop;
        // the reference is each controller's `torque`, sample by sample, on random states,
        // for uniform and per-component gains, with and without feedforward.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for n in [1, 2, 5] {
            let arm = Arm::uniform(n, Segment::new(SegmentParams::default()).unwrap()).unwrap();
            let target: Vec<Vector2<f64>> =
                (0..n).map(|_| Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0))).collect();
            let rows: Vec<[f64; 2]> =
                (0..n).map(|_| [rng.random_range(1.0..30.0), rng.random_range(1.0..30.0)]).collect();
            let gains = Gains::per_component(&rows, &rows).unwrap();
            let laws: [Box<dyn Controller>; 3] = [
                Box::new(Pd::new(20.0, 8.0, &target).unwrap()),
                Box::new(PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap()),
                Box::new(PdFeedforward::with_gains(&arm, gains, &target, &NoH).unwrap()),
            ];
            for law in &laws {
                let sys = ClosedLoop::new(&arm, &NoH, &**law).unwrap();
                assert!(sys.law.is_some(), "a continuous linear law is evaluated by the loop");
                let (dim, n2, count) = (arm.state_dim(), 2 * n, 7);
                let times: Vec<f64> = (0..count).map(|j| 0.1 * j as f64).collect();
                let states: Vec<f64> = (0..count * dim).map(|_| rng.random_range(-3.0..3.0)).collect();
                let mut together = vec![0.0; count * n2];
                sys.torques(&times, &states, &mut together);
                sys.torques(&[], &[], &mut []);
                for (j, y) in states.chunks_exact(dim).enumerate() {
                    let mut one = vec![0.0; n2];
                    law.torque(times[j], &y[..n2], &y[n2..], &[], &mut one);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&together[j * n2..(j + 1) * n2]), bits(&one), "{n} segments, sample {j}");
                }
            }
        }
    }

    #[test]
    fn fused_pass_gives_the_same_bits_on_every_instruction_set() {
        // The fused pass as dispatched (AVX2 on a CPU that has it) against the same code
        // compiled for the baseline target (pulp's scalar back end), on arms whose
        // component counts leave every tail (a group of 4, then 0 to 3 one by one) after
        // whole blocks of 8, uniform and graded, with uniform and per-component gains,
        // with and without feedforward and h, and states whose `lκ` passes π/4 in some
        // blocks (libm's sine there).
        eprintln!("fused pass dispatched to {:?}", pulp::Arch::new());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let sv = SineViscous::new(-0.3, -0.1).unwrap();
        for n in (1..=13).chain([300]) {
            for graded in [false, true] {
                let segs = (0..n).map(|i| {
                    let f = if graded { 1.0 + 0.05 * i as f64 } else { 1.0 };
                    Segment::new(SegmentParams { inertia_density: 0.05 / f, length: 0.5 * f, ..Default::default() })
                });
                let arm = Arm::new(segs.collect::<Result<_>>().unwrap()).unwrap();
                let target: Vec<Vector2<f64>> =
                    (0..n).map(|_| Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0))).collect();
                let rows = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<[f64; 2]> {
                    (0..n).map(|_| [rng.random_range(1.0..30.0), rng.random_range(1.0..30.0)]).collect()
                };
                let gains = Gains::per_component(&rows(&mut rng), &rows(&mut rng)).unwrap();
                let laws: [Box<dyn Controller>; 3] = [
                    Box::new(Pd::new(20.0, 8.0, &target).unwrap()),
                    Box::new(PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap()),
                    Box::new(PdFeedforward::with_gains(&arm, gains, &target, &NoH).unwrap()),
                ];
                for law in &laws {
                    for h in [&sv as &dyn HModel, &NoH] {
                        let sys = ClosedLoop::new(&arm, h, &**law).unwrap();
                        let f = sys.fused.as_ref().expect("a linear law with a componentwise h is fused");
                        // Small and large curvatures: about one block in four has an
                        // argument past π/4.
                        let y: Vec<f64> = (0..arm.state_dim())
                            .map(|k| rng.random_range(-1.0..1.0) * if k % 29 == 0 { 4.0 } else { 0.5 })
                            .collect();
                        let (mut fast, mut base) = (vec![0.0; y.len()], vec![0.0; y.len()]);
                        sys.fused_pairs(&y, &mut fast, 0..2 * n);
                        FusedPass { coef: &sys.coef, f, y: &y, dy: &mut base, pairs: 0..2 * n }
                            .with_simd(pulp::Scalar::new());
                        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&fast), bits(&base), "n = {n}, graded = {graded}");
                    }
                }
            }
        }
    }
}
