//! An exponential Runge–Kutta method for systems with a known linear part.

use crate::error::{FailureKind, IntegrationError, Result, require_positive};
use crate::integrate::lanes::{LANES, Lanes};
use crate::integrate::phi::{Phi, apply, phis_of_scaled};
use crate::integrate::stepper::{Mode, Stages, StepState, Stepper, forward_to_stepper};
use crate::integrate::{Block, Integrator, OdeSystem, StepControl, Tolerance};
use std::cell::RefCell;

/// Which linear part [`Exponential`] treats exactly.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Linearisation {
    /// The system's [`linear_part`](OdeSystem::linear_part), fixed for the run: the
    /// φ-functions are recomputed only when the step size changes.
    Fixed,
    /// The Jacobian blocks at the start of every step
    /// ([`jacobian_blocks`](OdeSystem::jacobian_blocks); exponential Rosenbrock-type), so
    /// that only the second-order remainder of `f` is explicit; the fixed linear part for
    /// a system that does not provide them. The default.
    #[default]
    EveryStep,
}

/// Krogstad's exponential Runge–Kutta method (ETDRK4-B; Krogstad, *J. Comput. Phys.* 203,
/// 2005) with an embedded second-order estimate, for `ẏ = L y + g(t, y)` with `L` the
/// system's 2×2-block linear part ([`OdeSystem::linear_part`]).
///
/// With `φ_k` of `hL/2` and of `hL` (and `g_i` the remainder `f − L y` at stage `i`):
///
/// ```text
/// U2 = φ0(hL/2) y + (h/2) φ1(hL/2) g1                              c = 1/2
/// U3 = U2 + h φ2(hL/2) (g2 − g1)                                   c = 1/2
/// U4 = φ0(hL) y + h [φ1 g1 + 2 φ2 (g3 − g1)]                       c = 1
/// y+ = φ0(hL) y + h [φ1 g1 + φ2 (−3g1 + 2g2 + 2g3 − g4) + 4 φ3 (g1 − g2 − g3 + g4)]
/// ```
///
/// The linear part is integrated exactly: with `g` constant the step is exact for any `h`,
/// so the step size is set by the accuracy of the remainder, not by the stiffness of `L`
/// (the explicit methods' stability limit, which holds dopri5 at `h ≈ 0.06` s on
/// fig5-bench). The embedded solution is the exponential trapezoidal rule on the same
/// step, `ŷ = φ0 y + h [(φ1 − φ2) g1 + φ2 g5]` with `g5` at `y+` (first-same-as-last: it is
/// also the next step's `g1`), so a step costs four evaluations. It is second order, so the
/// estimate is pessimistic for the fourth-order solution; unlike an estimate that only
/// compares stages at equal times, it also sees the error of a time-dependent forcing.
///
/// Why this method: Lawson (integrating-factor) methods are not exact for a constant
/// forcing, which the feedforward of eq. (11) is, so their error grows with `h‖L‖`;
/// exponential Rosenbrock methods such as exprb43 lose their order unless `L` is the exact
/// Jacobian at every step, which a fixed or approximate `L` is not. Krogstad's method
/// keeps order four for any `L` (classically; stiff order three in the worst case), so
/// both a fixed linear part and a refreshed one ([`Linearisation`]) are correct.
///
/// φ-functions: by scaling and squaring of a Taylor series (no eigenvalues, so no special
/// case for repeated or complex ones), cached for the step size and the linear part of the
/// last attempt. Dense output is the method's continuous extension (the weights with
/// `θ`-scaled φ-functions: exact on the linear part, third order); see
/// [`interpolate`](Exponential::interpolate) for how successive output times in one step
/// share their φ-functions.
///
/// A system without a linear part is refused at [`init`](Integrator::init) with
/// [`FailureKind::NoLinearPart`].
#[derive(Debug, Clone)]
pub struct Exponential {
    core: Stepper,
    exp: ExpStages,
}

#[derive(Debug, Clone)]
struct ExpStages {
    linearisation: Linearisation,
    /// The distinct blocks of the current step's linear part (bit for bit): the φ-functions
    /// are computed once per distinct block, so an arm whose segments move alike (every
    /// uniform arm from rest) pays for two blocks, not for one per pair.
    blocks: Vec<Block>,
    /// Per pair, the index of its block in `blocks`; empty when one block serves every pair.
    which: Vec<u32>,
    /// `blocks` and `which` being built by [`ExpStages::set_blocks`].
    next_blocks: Vec<Block>,
    next_which: Vec<u32>,
    /// `(φ(hL/2), φ(hL))` per distinct block, valid for step `phi_h` (NaN: stale).
    phis: Vec<(Phi, Phi)>,
    phi_h: f64,
    /// `g1 … g4` of the last attempt.
    g: [Vec<f64>; 4],
    /// A stage state.
    u: Vec<f64>,
    /// A stage slope; after an attempt, `f(t + h, y+)` (the next step's first slope).
    f: Vec<f64>,
    /// Scratch for the Jacobian blocks of [`Linearisation::EveryStep`].
    jac: Vec<Block>,
    /// Counts accepted steps and restarts: the step the dense output's state belongs to.
    step: u64,
    /// Counts changes of `blocks`: the linear part cached φ-functions belong to.
    generation: u64,
    /// The dense output's running state ([`Exponential::interpolate`] takes `&self`).
    dense: RefCell<Dense>,
    /// The widest instruction set the CPU has, detected once.
    simd: pulp::Arch,
}

/// The dense output's state between output times of one step (see
/// [`Exponential::interpolate`]).
#[derive(Debug, Clone, Default)]
struct Dense {
    /// `ExpStages::step` of the step the state belongs to (0: none yet).
    step: u64,
    /// The time the state describes.
    s: f64,
    /// At time `s`, per group of [`LANES`] pairs (zero beyond `n`): the solution, and the
    /// step's forcing polynomial with its first two derivatives.
    groups: Vec<GroupState>,
    /// The spacing `δ` whose φ-functions `lanes` holds, and the `ExpStages::generation` of
    /// the blocks they belong to (0: none yet).
    delta: f64,
    generation: u64,
    /// The φ-functions of `δL`, once per distinct block: the scratch `lanes` is laid out
    /// from (kept so that refreshing it allocates nothing).
    phis: Vec<Phi>,
    /// The φ-functions of `θhL` for the first output time of a step, once per distinct
    /// block (scratch, kept so that it allocates nothing).
    start_phis: Vec<Phi>,
    /// `φ0 … φ3` of `δL` and the block `L` laid out for [`propagate`]: per group of
    /// [`LANES`] pairs, each matrix entry across the group's pairs (zero beyond `n`).
    lanes: Vec<PairLanes>,
}

/// The dense output's state of one group of [`LANES`] pairs: each a pair `(x, v)` across
/// the group.
#[derive(Debug, Clone, Copy, Default)]
struct GroupState {
    /// The solution.
    y: [Lanes; 2],
    /// The forcing polynomial `p`, `p′` and `p″`.
    p: [Lanes; 2],
    dp: [Lanes; 2],
    ddp: [Lanes; 2],
}

impl GroupState {
    /// Pair `k`'s entries of `self.y`, `p`, `p′`, `p″` (`k` a lane).
    #[cfg(test)]
    fn pair(&self, k: usize) -> [[f64; 2]; 4] {
        [self.y, self.p, self.dp, self.ddp].map(|v| [v[0].0[k], v[1].0[k]])
    }
}

/// A 2×2 matrix per lane, entries `[m00, m01, m10, m11]`.
type MatLanes = [Lanes; 4];

/// For one group of pairs: `φ0 … φ3` of `δL` and the block `L` itself.
type PairLanes = [MatLanes; 5];

/// `M·v` lane by lane, as [`apply`].
#[inline(always)]
fn apply_lanes(m: &MatLanes, v: [Lanes; 2]) -> [Lanes; 2] {
    [m[0] * v[0] + m[1] * v[1], m[2] * v[0] + m[3] * v[1]]
}

/// `a + c·b` lane by lane, as [`lin`].
#[inline(always)]
fn lin_lanes(a: [Lanes; 2], c: Lanes, b: [Lanes; 2]) -> [Lanes; 2] {
    [a[0] + c * b[0], a[1] + c * b[1]]
}

/// How many output times of one spacing [`propagate`] advances together.
const RUN: usize = 64;

/// Advances the dense output's state `(y, p, p′)` (given `p″`) by one output spacing `δ`
/// per entry of `rs`, for every pair, [`LANES`] pairs at a time: per pair,
/// `y ← φ0 y + δ φ1 p + δ² φ2 p′ + δ³ φ3 p″`, `p ← p + δ p′ + (δ²/2) p″`, `p′ ← p′ + δ p″`,
/// then the first-order correction `r·(L y + p)`, `r p′`, `r p″` for the spacing's
/// difference `r` (`rs[j]` at time `j`), in the order the pair-by-pair loop used (so the
/// same bits). The new `y` of time `j` is written to row `j` of `out` (rows of `dim`
/// values, layout `(x, v)`, `dim/2` pairs, no padding). Each group of pairs goes through
/// all the times before the next (the groups are independent), so its state stays in
/// registers.
#[inline(always)]
fn propagate(lanes: &[PairLanes], powers: &[Lanes; 4], rs: &[f64], groups: &mut [GroupState], out: &mut [f64]) {
    let dim = out.len() / rs.len().max(1);
    let n = dim / 2;
    for (q, (g, m)) in groups.iter_mut().zip(lanes).enumerate() {
        let mut state = *g;
        let fixed = Fixed::new(m, powers, &state);
        let lo = q * LANES;
        let rows = rs.iter().zip(out.chunks_exact_mut(dim));
        // A whole group writes four values per half (fixed-size copies), the last one the
        // pairs it has.
        if n - lo >= LANES {
            for (&r, row) in rows {
                state = advance(m, powers, &fixed, r, state);
                let (x, v) = row.split_at_mut(n);
                x[lo..lo + LANES].copy_from_slice(&state.y[0].0);
                v[lo..lo + LANES].copy_from_slice(&state.y[1].0);
            }
        } else {
            let width = n - lo;
            for (&r, row) in rows {
                state = advance(m, powers, &fixed, r, state);
                let (x, v) = row.split_at_mut(n);
                x[lo..].copy_from_slice(&state.y[0].0[..width]);
                v[lo..].copy_from_slice(&state.y[1].0[..width]);
            }
        }
        *g = state;
    }
}

/// The terms of [`advance`] that stay the same across a run of output times (they depend
/// only on `p″`, which is constant within a step, and the spacing): computed once per
/// group, with the bits each time's own evaluation would give.
struct Fixed {
    /// `δ³ φ3 p″`.
    cubic: [Lanes; 2],
    /// `(δ²/2) p″`.
    half_square: [Lanes; 2],
    /// `δ p″`.
    linear: [Lanes; 2],
}

impl Fixed {
    #[inline(always)]
    fn new(m: &PairLanes, powers: &[Lanes; 4], s: &GroupState) -> Fixed {
        let [dl, _, d3, half_d2] = *powers;
        let scaled = |c: Lanes, v: [Lanes; 2]| [c * v[0], c * v[1]];
        Fixed {
            cubic: scaled(d3, apply_lanes(&m[3], s.ddp)),
            half_square: scaled(half_d2, s.ddp),
            linear: scaled(dl, s.ddp),
        }
    }
}

/// `a + b` lane by lane.
#[inline(always)]
fn add_lanes(a: [Lanes; 2], b: [Lanes; 2]) -> [Lanes; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

/// One group's state advanced by one spacing (see [`propagate`]), with the constant
/// terms `fixed`: `a + c·b` with `c·b` taken from `fixed` is the same sum, bit for bit.
#[inline(always)]
fn advance([e, p1, p2, _, block]: &PairLanes, powers: &[Lanes; 4], fixed: &Fixed, r: f64, s: GroupState) -> GroupState {
    let [dl, d2, _, _] = *powers;
    let GroupState { y, p, dp, ddp } = s;
    let r = Lanes::splat(r);
    let yv = add_lanes(
        lin_lanes(lin_lanes(apply_lanes(e, y), dl, apply_lanes(p1, p)), d2, apply_lanes(p2, dp)),
        fixed.cubic,
    );
    let pv = add_lanes(lin_lanes(p, dl, dp), fixed.half_square);
    let dpv = add_lanes(dp, fixed.linear);
    let ly = apply_lanes(block, yv);
    let y = lin_lanes(yv, r, add_lanes(ly, pv));
    GroupState { y, p: lin_lanes(pv, r, dpv), dp: lin_lanes(dpv, r, ddp), ddp }
}

impl Exponential {
    /// Adaptive steps with tolerances `rtol`, `atol`, the linear part refreshed every step.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for non-positive tolerances.
    pub fn new(rtol: f64, atol: f64) -> Result<Self> {
        Self::adaptive(StepControl::new(Tolerance::new(rtol, atol)?))
    }

    /// Adaptive steps under `control`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for bad safeguards.
    pub fn adaptive(control: StepControl) -> Result<Self> {
        control.validate()?;
        Ok(Self::with_mode(Mode::Adaptive(control)))
    }

    /// A fixed step `dt` (for order studies).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `dt` is finite and > 0.
    pub fn fixed(dt: f64) -> Result<Self> {
        require_positive("dt", dt)?;
        Ok(Self::with_mode(Mode::Fixed { dt }))
    }

    /// The same method with linear part `linearisation`.
    pub fn with_linearisation(mut self, linearisation: Linearisation) -> Self {
        self.exp.linearisation = linearisation;
        self
    }

    fn with_mode(mode: Mode) -> Self {
        Exponential {
            core: Stepper::new(mode),
            exp: ExpStages {
                linearisation: Linearisation::default(),
                blocks: Vec::new(),
                which: Vec::new(),
                next_blocks: Vec::new(),
                next_which: Vec::new(),
                phis: Vec::new(),
                phi_h: f64::NAN,
                g: Default::default(),
                u: Vec::new(),
                f: Vec::new(),
                jac: Vec::new(),
                step: 0,
                generation: 0,
                dense: RefCell::new(Dense::default()),
                simd: pulp::Arch::new(),
            },
        }
    }

    /// The step size the next step will try.
    pub fn next_step_size(&self) -> f64 {
        self.core.sizer.h
    }
}

/// A state of `n` pairs (layout `(x, v)`) as its halves, each exactly `n` long, so that
/// pair `k < n` is read without a bounds check.
#[derive(Clone, Copy)]
struct Pairs<'a>(&'a [f64], &'a [f64]);

impl<'a> Pairs<'a> {
    #[inline(always)]
    fn of(y: &'a [f64], n: usize) -> Pairs<'a> {
        let (x, v) = y[..2 * n].split_at(n);
        Pairs(x, v)
    }

    #[inline(always)]
    fn get(&self, k: usize) -> [f64; 2] {
        [self.0[k], self.1[k]]
    }
}

/// [`Pairs`] to write.
struct PairsMut<'a>(&'a mut [f64], &'a mut [f64]);

impl<'a> PairsMut<'a> {
    #[inline(always)]
    fn of(y: &'a mut [f64], n: usize) -> PairsMut<'a> {
        let (x, v) = y[..2 * n].split_at_mut(n);
        PairsMut(x, v)
    }

    #[inline(always)]
    fn get(&self, k: usize) -> [f64; 2] {
        [self.0[k], self.1[k]]
    }

    #[inline(always)]
    fn set(&mut self, k: usize, p: [f64; 2]) {
        (self.0[k], self.1[k]) = (p[0], p[1]);
    }
}

#[inline(always)]
fn lin(a: [f64; 2], ca: f64, b: [f64; 2]) -> [f64; 2] {
    [a[0] + ca * b[0], a[1] + ca * b[1]]
}

impl ExpStages {
    /// Sets the linear part to `blocks` (one shared by every pair, or one per pair), kept as
    /// its distinct blocks and each pair's index among them.
    fn set_blocks(&mut self, blocks: &[Block]) {
        /// Beyond this many distinct blocks, a pair's block is only compared with its two
        /// predecessors' (the same component of the previous segment, the other component
        /// of its own), which finds the repeats of an arm whose segments move alike.
        const SCAN: usize = 8;
        let same =
            |a: &Block, b: &Block| a.iter().flatten().zip(b.iter().flatten()).all(|(x, y)| x.to_bits() == y.to_bits());
        let (distinct, which) = (&mut self.next_blocks, &mut self.next_which);
        distinct.clear();
        which.clear();
        for (k, b) in blocks.iter().enumerate() {
            let found = if distinct.len() <= SCAN {
                distinct.iter().position(|d| same(d, b))
            } else {
                [k.checked_sub(2), k.checked_sub(1)]
                    .into_iter()
                    .flatten()
                    .map(|j| which[j] as usize)
                    .find(|&i| same(&distinct[i], b))
            };
            which.push(found.unwrap_or_else(|| {
                distinct.push(*b);
                distinct.len() - 1
            }) as u32);
        }
        if distinct.len() == 1 {
            which.clear();
        }
        if self.blocks != *distinct || self.which != *which {
            std::mem::swap(&mut self.blocks, distinct);
            std::mem::swap(&mut self.which, which);
            self.phi_h = f64::NAN;
            self.generation += 1;
        }
    }

    /// The φ-functions for step `h`, recomputed only when `h` or the linear part changed.
    fn update_phis(&mut self, h: f64) {
        if self.phi_h == h {
            return;
        }
        self.phis.resize(self.blocks.len(), Default::default());
        let phis = &mut self.phis;
        phis_of_scaled(self.simd, h, &self.blocks, |b, half, full| phis[b] = (*half, *full));
        self.phi_h = h;
    }
}

impl Stages for ExpStages {
    fn error_order(&self) -> u32 {
        2
    }

    fn prepare(&mut self, sys: &mut dyn OdeSystem, t0: f64, n: usize) -> Result<(), IntegrationError> {
        let pairs = n / 2;
        let blocks = match sys.linear_part() {
            Some(b) if n % 2 == 0 && (b.len() == 1 || b.len() == pairs) && !b.is_empty() => b,
            _ => return Err(IntegrationError { t: t0, kind: FailureKind::NoLinearPart }),
        };
        // Room for one block per pair, so that a refresh never allocates inside a step.
        for v in [&mut self.blocks, &mut self.next_blocks] {
            v.reserve(pairs);
        }
        for v in [&mut self.which, &mut self.next_which] {
            v.reserve(pairs);
        }
        self.phis.reserve(pairs);
        self.set_blocks(blocks);
        self.phi_h = f64::NAN;
        self.step += 1;
        self.generation += 1;
        let dense = self.dense.get_mut();
        let groups = pairs.div_ceil(LANES);
        dense.groups.clear();
        dense.groups.resize(groups, GroupState::default());
        dense.phis.reserve(pairs);
        dense.start_phis.reserve(pairs);
        dense.lanes.reserve(groups);
        self.jac.resize(pairs, [[0.0; 2]; 2]);
        for v in self.g.iter_mut().chain([&mut self.u, &mut self.f]) {
            v.resize(n, 0.0);
        }
        Ok(())
    }

    fn begin_step(&mut self, sys: &mut dyn OdeSystem, state: &mut StepState) {
        let d = &state.dense;
        if self.linearisation == Linearisation::EveryStep {
            let mut jac = std::mem::take(&mut self.jac);
            if sys.jacobian_blocks(d.t1, &d.y1, &mut jac) {
                self.set_blocks(&jac);
            }
            self.jac = jac;
        }
    }

    fn attempt(
        &mut self,
        sys: &mut dyn OdeSystem,
        state: &mut StepState,
        h: f64,
        tolerance: Option<&Tolerance>,
    ) -> Option<f64> {
        self.update_phis(h);
        let d = &state.dense;
        let (t, y) = (d.t1, &d.y1);
        let n = y.len() / 2;
        let which = if self.which.is_empty() { &[][..] } else { &self.which[..n] };
        let [g1, g2, g3, g4] = &mut self.g;
        let (yk, f1) = (Pairs::of(y, n), Pairs::of(&d.f1, n));
        // Each remainder `g = f − L u` of the slope after the linear part is formed in the
        // pass that first uses it, pair by pair (the same operations as a pass of its own,
        // so the same bits): at large N a step is memory-bound, and this saves re-reading
        // the state and `g` once per stage. Stage 2 and 3 at t + h/2. (Each pass reads and
        // writes through halves of exactly `n` values, so that pair `k < n` needs no
        // bounds check.)
        {
            let (mut g1, mut u) = (PairsMut::of(g1, n), PairsMut::of(&mut self.u, n));
            for k in 0..n {
                let b = at(which, k);
                let Phi([e, p1, ..]) = self.phis[b].0;
                let yk = yk.get(k);
                let a1 = sub_linear(&self.blocks[b], yk, f1.get(k));
                g1.set(k, a1);
                u.set(k, lin(apply(&e, yk), 0.5 * h, apply(&p1, a1)));
            }
        }
        sys.rhs(t + 0.5 * h, &self.u, &mut self.f);
        {
            let (mut g2, g1, f) = (PairsMut::of(g2, n), Pairs::of(g1, n), Pairs::of(&self.f, n));
            let mut us = PairsMut::of(&mut self.u, n);
            for k in 0..n {
                let b = at(which, k);
                let Phi([_, _, p2, _]) = self.phis[b].0;
                let u = us.get(k);
                let a = sub_linear(&self.blocks[b], u, f.get(k));
                g2.set(k, a);
                let g = g1.get(k);
                us.set(k, lin(u, h, apply(&p2, [a[0] - g[0], a[1] - g[1]])));
            }
        }
        sys.rhs(t + 0.5 * h, &self.u, &mut self.f);
        // Stage 4 at t + h.
        {
            let (mut g3, g1, f) = (PairsMut::of(g3, n), Pairs::of(g1, n), Pairs::of(&self.f, n));
            let mut u = PairsMut::of(&mut self.u, n);
            for k in 0..n {
                let b = at(which, k);
                let Phi([e, p1, p2, _]) = self.phis[b].1;
                let a3 = sub_linear(&self.blocks[b], u.get(k), f.get(k));
                g3.set(k, a3);
                let a1 = g1.get(k);
                let w = lin(apply(&p1, a1), 2.0, apply(&p2, [a3[0] - a1[0], a3[1] - a1[1]]));
                u.set(k, lin(apply(&e, yk.get(k)), h, w));
            }
        }
        sys.rhs(t + h, &self.u, &mut self.f);
        // The solution, then its slope (the next step's first, and g5 of the estimate).
        {
            let (mut g4, g1, g2, g3) = (PairsMut::of(g4, n), Pairs::of(g1, n), Pairs::of(g2, n), Pairs::of(g3, n));
            let (u, f, mut y_new) = (Pairs::of(&self.u, n), Pairs::of(&self.f, n), PairsMut::of(&mut state.y_new, n));
            for k in 0..n {
                let b = at(which, k);
                let Phi([e, p1, p2, p3]) = self.phis[b].1;
                let a4 = sub_linear(&self.blocks[b], u.get(k), f.get(k));
                g4.set(k, a4);
                let (a1, a2, a3) = (g1.get(k), g2.get(k), g3.get(k));
                let c2 = std::array::from_fn(|i| -3.0 * a1[i] + 2.0 * a2[i] + 2.0 * a3[i] - a4[i]);
                let c3 = std::array::from_fn(|i| 4.0 * (a1[i] - a2[i] - a3[i] + a4[i]));
                let w = lin(lin(apply(&p1, a1), 1.0, apply(&p2, c2)), 1.0, apply(&p3, c3));
                y_new.set(k, lin(apply(&e, yk.get(k)), h, w));
            }
        }
        sys.rhs(t + h, &state.y_new, &mut self.f);
        state.stats.rhs_evals += 4;
        let Some(tolerance) = tolerance else { return Some(0.0) };
        // err = y+ − ŷ = h [φ2 (−2g1 + 2g2 + 2g3 − g4 − g5) + 4 φ3 (g1 − g2 − g3 + g4)],
        // written into `u` (free now).
        {
            let (g1, g2, g3, g4) = (Pairs::of(g1, n), Pairs::of(g2, n), Pairs::of(g3, n), Pairs::of(g4, n));
            let (y_new, f, mut u) = (Pairs::of(&state.y_new, n), Pairs::of(&self.f, n), PairsMut::of(&mut self.u, n));
            for k in 0..n {
                let b = at(which, k);
                let Phi([_, _, p2, p3]) = self.phis[b].1;
                let (a1, a2, a3, a4) = (g1.get(k), g2.get(k), g3.get(k), g4.get(k));
                let a5 = sub_linear(&self.blocks[b], y_new.get(k), f.get(k));
                let c2 = std::array::from_fn(|i| -2.0 * a1[i] + 2.0 * a2[i] + 2.0 * a3[i] - a4[i] - a5[i]);
                let c3 = std::array::from_fn(|i| 4.0 * (a1[i] - a2[i] - a3[i] + a4[i]));
                let e = lin(apply(&p2, c2), 1.0, apply(&p3, c3));
                u.set(k, [h * e[0], h * e[1]]);
            }
        }
        Some(tolerance.error_norm(&self.u, y, &state.y_new))
    }

    fn end_slope(&mut self, _sys: &mut dyn OdeSystem, state: &mut StepState) {
        std::mem::swap(&mut state.dense.f1, &mut self.f);
        self.step += 1;
    }
}

/// `c·M`.
#[cfg(test)]
fn scaled(c: f64, m: &Block) -> Block {
    [[c * m[0][0], c * m[0][1]], [c * m[1][0], c * m[1][1]]]
}

/// The index of pair `k`'s block (`which` empty: the one shared block).
#[inline(always)]
fn at(which: &[u32], k: usize) -> usize {
    if which.is_empty() { 0 } else { which[k] as usize }
}

/// `f − M y` for one pair: the remainder of the slope `f` after the linear part.
#[inline(always)]
fn sub_linear(m: &Block, y: [f64; 2], f: [f64; 2]) -> [f64; 2] {
    let ly = apply(m, y);
    [f[0] - ly[0], f[1] - ly[1]]
}

impl Integrator for Exponential {
    fn name(&self) -> &str {
        match self.core.mode {
            Mode::Fixed { .. } => "exponential-fixed",
            Mode::Adaptive(_) => "exponential",
        }
    }

    forward_to_stepper!(exp);

    /// The continuous extension at `θ = (t − t0)/h`:
    /// `y(θ) = φ0(θhL) y0 + h [θ φ1 g1 + θ² φ2 (−3g1 + 2g2 + 2g3 − g4) + 4θ³ φ3 (g1 − g2 − g3 + g4)]`
    /// with `φ_k = φ_k(θhL)`, which is the step itself at `θ = 1`.
    ///
    /// That is the exact solution at `s = θh` of `ẏ = L y + p(s)`, `y(0) = y0`, with the
    /// quadratic forcing `p(s) = g1 + (c2/h) s + (c3/(2h²)) s²` (`c2 = −3g1 + 2g2 + 2g3 − g4`,
    /// `c3 = 4(g1 − g2 − g3 + g4)`), since `∫₀^s e^{(s−u)L} u^j/j! du = s^{j+1} φ_{j+1}(sL)`.
    /// So the next output time `s + δ` of the same step follows from the state at `s` by
    /// `y ← φ0(δL) y + δ φ1(δL) p + δ² φ2(δL) p′ + δ³ φ3(δL) p″`, with `p`, `p′` advanced
    /// as polynomials: on an output grid of spacing `δ`, the φ-functions of `δL` are computed
    /// once per distinct block and reused while the linear part stays the same, instead of
    /// those of `θhL` at every output time. A time is reached this way when it follows the
    /// last one asked for in the same step; the first of a step, or one asked for out of
    /// order, is evaluated from the step's start. The spacings of a grid `t0 + kΔ` differ by
    /// a few ulps of `t`: a spacing within `10⁻⁸` (relative) of the cached `δ` reuses its
    /// φ-functions and adds the first-order correction `r·ẏ = r (L y + p)` for the
    /// difference `r`, whose error `r²|ÿ|/2` is far below rounding.
    fn interpolate(&self, t: f64, out: &mut [f64]) {
        self.interpolate_many(std::slice::from_ref(&t), out);
    }

    /// All of `times` in one pass under the CPU's widest instruction set: per time, the
    /// checks and the propagation of [`interpolate`](Integrator::interpolate) without a
    /// call, a dispatch or a borrow of its own (a step spans dozens of output times).
    fn interpolate_many(&self, times: &[f64], out: &mut [f64]) {
        let mut dense = self.exp.dense.borrow_mut();
        self.exp.simd.dispatch(Outputs { stepper: self, dense: &mut dense, times, out });
    }
}

/// The arguments of [`Exponential::interpolate_many`], to run it under the widest
/// instruction set the CPU has (as the explicit methods' kernels).
struct Outputs<'a> {
    stepper: &'a Exponential,
    dense: &'a mut Dense,
    times: &'a [f64],
    out: &'a mut [f64],
}

impl pulp::WithSimd for Outputs<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Outputs { stepper, dense, times, out } = self;
        let d = &stepper.core.state.dense;
        let x = &stepper.exp;
        let h = d.t1 - d.t0;
        let dim = d.y1.len();
        let mut j = 0;
        while j < times.len() {
            let (t, row) = (times[j], &mut out[j * dim..(j + 1) * dim]);
            j += 1;
            if h == 0.0 || t == d.t1 {
                row.copy_from_slice(&d.y1);
                continue;
            }
            if !(dense.step == x.step && t > dense.s) {
                x.dense_from_step_start(dense, d.t0, &d.y0, h, t, row);
                continue;
            }
            // Every output time after a step's first: most of them. The rare paths are
            // out of line, so that this one stays small.
            let delta = t - dense.s;
            let mut r = delta - dense.delta;
            if !(dense.generation == x.generation && r.abs() <= 1e-8 * dense.delta) {
                x.refresh_dense_phis(dense, delta, dim / 2);
                r = 0.0;
            }
            // This time and the following ones at the same spacing (within 1e-8, with the
            // checks above) advance together, up to `RUN` of them.
            let dl = dense.delta;
            let (first, mut s, mut rs, mut m) = (j - 1, t, [0.0; RUN], 1);
            rs[0] = r;
            while m < RUN && j < times.len() {
                let t = times[j];
                let r = (t - s) - dl;
                if t == d.t1 || !(t > s && r.abs() <= 1e-8 * dl) {
                    break;
                }
                (rs[m], s, m, j) = (r, t, m + 1, j + 1);
            }
            let powers = [dl, dl * dl, dl * dl * dl, 0.5 * (dl * dl)].map(Lanes::splat);
            propagate(&dense.lanes, &powers, &rs[..m], &mut dense.groups, &mut out[first * dim..j * dim]);
            dense.s = s;
        }
    }
}

impl ExpStages {
    /// The dense output's φ-functions of `δL` for spacing `delta`, laid out in lanes for
    /// [`propagate`], when the spacing or the linear part changed.
    #[cold]
    #[inline(never)]
    fn refresh_dense_phis(&self, dense: &mut Dense, delta: f64, n: usize) {
        dense.phis.resize(self.blocks.len(), Phi::default());
        let phis = &mut dense.phis;
        phis_of_scaled(self.simd, delta, &self.blocks, |b, _, full| phis[b] = *full);
        let entries = |m: &Block| [m[0][0], m[0][1], m[1][0], m[1][1]];
        dense.lanes.clear();
        dense.lanes.extend((0..n.div_ceil(LANES)).map(|q| {
            let mut group = [[Lanes::default(); 4]; 5];
            for k in (q * LANES..n).take(LANES) {
                let b = at(&self.which, k);
                let Phi(phis) = &dense.phis[b];
                for (g, m) in group.iter_mut().zip(phis.iter().chain([&self.blocks[b]])) {
                    for (entry, v) in g.iter_mut().zip(entries(m)) {
                        entry.0[k - q * LANES] = v;
                    }
                }
            }
            group
        }));
        dense.delta = delta;
        dense.generation = self.generation;
    }

    /// The continuous extension at `t` evaluated from the step's start `(t0, y0)` (step
    /// `h`), which also sets the dense output's running state there: the first output
    /// time of a step, or one asked for out of order.
    #[inline(never)]
    fn dense_from_step_start(&self, dense: &mut Dense, t0: f64, y0: &[f64], h: f64, t: f64, out: &mut [f64]) {
        let n = out.len() / 2;
        let theta = (t - t0) / h;
        let th = theta * h;
        let [g1, g2, g3, g4] = self.g.each_ref().map(|g| Pairs::of(g, n));
        let (y0, mut out) = (Pairs::of(y0, n), PairsMut::of(out, n));
        // The φ-functions of θhL once per distinct block.
        let phis = &mut dense.start_phis;
        phis.resize(self.blocks.len(), Phi::default());
        phis_of_scaled(self.simd, th, &self.blocks, |b, _, full| phis[b] = *full);
        let (b1, b2) = (1.0 / h, 1.0 / (h * h));
        for k in 0..n {
            let Phi([e, p1, p2, p3]) = dense.start_phis[at(&self.which, k)];
            let (a1, a2, a3, a4) = (g1.get(k), g2.get(k), g3.get(k), g4.get(k));
            let c2 = std::array::from_fn(|i| -3.0 * a1[i] + 2.0 * a2[i] + 2.0 * a3[i] - a4[i]);
            let c3 = std::array::from_fn(|i| 4.0 * (a1[i] - a2[i] - a3[i] + a4[i]));
            let w = lin(lin(apply(&p1, a1), theta, apply(&p2, c2)), theta * theta, apply(&p3, c3));
            let y = lin(apply(&e, y0.get(k)), th, w);
            out.set(k, y);
            // The forcing polynomial and its derivatives at s = θh, for the next output time.
            let (c2, c3) = ([b1 * c2[0], b1 * c2[1]], [b2 * c3[0], b2 * c3[1]]);
            let g = &mut dense.groups[k / LANES];
            let lane = k % LANES;
            for (v, value) in [&mut g.y, &mut g.p, &mut g.dp, &mut g.ddp].into_iter().zip([
                y,
                lin(lin(a1, th, c2), 0.5 * th * th, c3),
                lin(c2, th, c3),
                c3,
            ]) {
                v[0].0[lane] = value[0];
                v[1].0[lane] = value[1];
            }
        }
        dense.s = t;
        dense.step = self.step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ClosedLoop;
    use crate::integrate::phi::phi;
    use crate::paper::Fig5Bench;

    /// A pair's state of the dense output: `y`, `p`, `p′`, `p″`.
    type PairState = [[f64; 2]; 4];

    #[test]
    fn dense_output_in_lanes_gives_the_bits_of_the_pair_by_pair_propagation() {
        // The reference is the propagation written pair by pair, as it stood before the
        // lanes: the φ-functions of the spacing per pair's block, recomputed at the first
        // spacing of a step and reused (with the first-order correction for the difference
        // r) while the spacing stays within 1e-8 of it. 1, 3 and 5 segments give 2, 6 and
        // 10 pairs: one whole group, and groups zero-padded at the end; the start differs
        // per component, so the pairs have distinct blocks.
        for segments in [1, 3, 5] {
            let bench = Fig5Bench::new(segments).unwrap();
            let mut sys = ClosedLoop::new(bench.arm(), bench.h_model(), bench.controller()).unwrap();
            let dim = bench.arm().state_dim();
            let n = dim / 2;
            let y0: Vec<f64> = (0..dim).map(|i| 0.05 * (i as f64 - 2.0)).collect();
            let mut integ = Exponential::new(1e-6, 1e-9).unwrap();
            integ.init(&mut sys, 0.0, &y0).unwrap();
            let (dt, mut k_out, mut checked) = (0.01, 1usize, 0);
            while integ.t() < 2.0 {
                integ.step(&mut sys, 2.0).unwrap();
                let x = &integ.exp;
                let mut reference: Option<(f64, Vec<PairState>)> = None;
                let (mut ref_delta, mut ref_phis) = (f64::NAN, Vec::new());
                while (k_out as f64) * dt < integ.t() {
                    let t = k_out as f64 * dt;
                    let mut out = vec![0.0; dim];
                    integ.interpolate(t, &mut out);
                    match &mut reference {
                        None => {
                            // The step's first output comes from the step's start, in both.
                            let d = x.dense.borrow();
                            let state = (0..n)
                                .map(|k| {
                                    let [y, p, dp, ddp] = d.groups[k / LANES].pair(k % LANES);
                                    assert_eq!(y, [out[k], out[n + k]]);
                                    [y, p, dp, ddp]
                                })
                                .collect();
                            reference = Some((t, state));
                        }
                        Some((s, state)) => {
                            let delta = t - *s;
                            let mut r = delta - ref_delta;
                            if r.is_nan() || r.abs() > 1e-8 * ref_delta {
                                ref_phis = x.blocks.iter().map(|m| phi(&scaled(delta, m))).collect();
                                ref_delta = delta;
                                r = 0.0;
                            }
                            let dl = ref_delta;
                            let (d2, d3) = (dl * dl, dl * dl * dl);
                            for (k, [y, p, dp, ddp]) in state.iter_mut().enumerate() {
                                let b = at(&x.which, k);
                                let Phi([e, p1, p2, p3]) = ref_phis[b];
                                let yn = lin(
                                    lin(lin(apply(&e, *y), dl, apply(&p1, *p)), d2, apply(&p2, *dp)),
                                    d3,
                                    apply(&p3, *ddp),
                                );
                                let pn = lin(lin(*p, dl, *dp), 0.5 * d2, *ddp);
                                let dpn = lin(*dp, dl, *ddp);
                                *y = lin(yn, r, lin(apply(&x.blocks[b], yn), 1.0, pn));
                                *p = lin(pn, r, dpn);
                                *dp = lin(dpn, r, *ddp);
                                assert_eq!(
                                    [out[k].to_bits(), out[n + k].to_bits()],
                                    [y[0].to_bits(), y[1].to_bits()],
                                    "{segments} segments, pair {k}, t = {t}"
                                );
                            }
                            *s = t;
                            checked += 1;
                        }
                    }
                    k_out += 1;
                }
            }
            assert!(checked > 100, "{segments} segments: only {checked} propagated outputs");
        }
    }
}
