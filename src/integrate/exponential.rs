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
///
/// The state is the exact flow of the step's continuous extension on the grid
/// `σ_i = σ + iδ` from an anchor time `σ`: the solution at `σ_i`, `i = count`, and at the
/// anchor the forcing polynomial, from which every later time's forcing is evaluated
/// directly. The anchor is the step's first output time; it moves only when an output
/// time falls off the grid (more than `10⁻⁸ δ` away).
#[derive(Debug, Clone, Default)]
struct Dense {
    /// `ExpStages::step` of the step the state belongs to (0: none yet).
    step: u64,
    /// The last output time asked for (a time not after it restarts from the step's start).
    last: f64,
    /// The anchor `σ = s + lag`: the output time the grid started from (a step's first),
    /// and how far the anchor has moved since (the spacings it moved by, so not
    /// necessarily small).
    s: f64,
    lag: f64,
    /// How many spacings the solution is past the anchor.
    count: f64,
    /// Whether `groups`' grid terms belong to the current anchor and `delta`.
    on_grid: bool,
    /// Per group of [`LANES`] pairs (zero beyond `n`): the solution at `σ_count`, and the
    /// forcing polynomial at the anchor with its grid terms.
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
    /// The solution at `σ_count`.
    y: [Lanes; 2],
    /// The forcing polynomial `p`, `p′` and `p″` at the anchor `σ`.
    p: [Lanes; 2],
    dp: [Lanes; 2],
    ddp: [Lanes; 2],
    /// The forcing's share of the spacing from `σ_i`, `F_i = f0 + i (f1 + i f2)`, and the
    /// forcing polynomial at `σ_i`, `p(σ_i) = q0 + i (q1 + i q2)` (see [`propagate`]).
    f: [[Lanes; 2]; 3],
    q: [[Lanes; 2]; 3],
}

impl GroupState {
    /// The grid terms `f`, `q` of the anchor's forcing polynomial for spacing `delta`
    /// with the group's φ-functions of `δL`.
    #[inline(always)]
    fn set_grid(&mut self, [_, p1, p2, p3, _]: &PairLanes, delta: f64) {
        let (d1, d2, d3) = (delta, delta * delta, delta * delta * delta);
        let (d1, d2, d3, half_d2, half_d3) =
            (Lanes::splat(d1), Lanes::splat(d2), Lanes::splat(d3), Lanes::splat(0.5 * d2), Lanes::splat(0.5 * d3));
        let (p, dp, ddp) = (self.p, self.dp, self.ddp);
        self.f = [
            add_lanes(
                add_lanes(scale_lanes(d1, apply_lanes(p1, p)), scale_lanes(d2, apply_lanes(p2, dp))),
                scale_lanes(d3, apply_lanes(p3, ddp)),
            ),
            add_lanes(scale_lanes(d2, apply_lanes(p1, dp)), scale_lanes(d3, apply_lanes(p2, ddp))),
            scale_lanes(half_d3, apply_lanes(p1, ddp)),
        ];
        self.q = [p, scale_lanes(d1, dp), scale_lanes(half_d2, ddp)];
    }

    /// Moves the anchor `k` spacings of `delta` on (the solution stays where it is): `p`,
    /// `p′` advanced as polynomials.
    #[inline(always)]
    fn move_anchor(&mut self, k: f64, delta: f64) {
        let span = k * delta;
        let (span, half_span) = (Lanes::splat(span), Lanes::splat(0.5 * span));
        let (p, dp, ddp) = (self.p, self.dp, self.ddp);
        self.p = [p[0] + span * (dp[0] + half_span * ddp[0]), p[1] + span * (dp[1] + half_span * ddp[1])];
        self.dp = lin_lanes(dp, span, ddp);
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

/// `a + b` lane by lane.
#[inline(always)]
fn add_lanes(a: [Lanes; 2], b: [Lanes; 2]) -> [Lanes; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

/// `a + c·b` lane by lane, as [`lin`].
#[inline(always)]
fn lin_lanes(a: [Lanes; 2], c: Lanes, b: [Lanes; 2]) -> [Lanes; 2] {
    [a[0] + c * b[0], a[1] + c * b[1]]
}

/// `c·v` lane by lane.
#[inline(always)]
fn scale_lanes(c: Lanes, v: [Lanes; 2]) -> [Lanes; 2] {
    [c * v[0], c * v[1]]
}

/// `a + i (b + i c)` lane by lane.
#[inline(always)]
fn quadratic(i: Lanes, [a, b, c]: &[[Lanes; 2]; 3]) -> [Lanes; 2] {
    [a[0] + i * (b[0] + i * c[0]), a[1] + i * (b[1] + i * c[1])]
}

/// How many output times of one spacing [`propagate`] advances together.
const RUN: usize = 64;

/// Advances the dense output's state by one spacing `δ` per row of `out`, for every pair,
/// [`LANES`] pairs at a time, writing the solution at the `j`-th time to row `j` of `out`
/// (rows of `dim` values, layout `(x, v)`, `dim/2` pairs, no padding). The state is
/// `count` spacings past its anchor.
///
/// Per pair, with `p` the forcing polynomial at the anchor `σ`, the solution at
/// `σ_{i+1} = σ + (i + 1)δ` is `y_{i+1} = φ0 y_i + F_i`, with
/// `F_i = δ φ1 p(σ_i) + δ² φ2 p′(σ_i) + δ³ φ3 p″` the forcing's share of the spacing. As `p`
/// is quadratic, so is `F_i` in `i`: `F_i = f0 + i (f1 + i f2)` with
/// `f0 = δ φ1 p + δ² φ2 p′ + δ³ φ3 p″`, `f1 = δ² φ1 p′ + δ³ φ2 p″`, `f2 = (δ³/2) φ1 p″`
/// ([`GroupState::set_grid`]). Each time's forcing is evaluated on its own, off the
/// recurrence, so the recurrence linking one time to the next is one matrix-vector product
/// and an addition: its latency, not the forcing's, sets the pace.
///
/// With `CORRECTED`, the `j`-th output time lies `r_j` (entry `j` of `offsets`) from its
/// grid time, and the output is `y + r_j ẏ = y + r_j (L y + p(σ))`, whose error
/// `r_j² |ÿ|/2` is far below rounding; the correction is applied to the output, not to the
/// state, which stays on the grid. Without it (`offsets` unused) the output is the state
/// at the grid time itself ([`Integrator::interpolate_grid`]).
/// Each group of pairs goes through all the times before the next (the groups are
/// independent), so its state stays in registers.
#[inline(always)]
fn propagate<const CORRECTED: bool>(
    lanes: &[PairLanes],
    count: f64,
    offsets: &[f64],
    dim: usize,
    groups: &mut [GroupState],
    out: &mut [f64],
) {
    let n = dim / 2;
    for (q, (g, m)) in groups.iter_mut().zip(lanes).enumerate() {
        let mut y = g.y;
        let mut i = Lanes::splat(count);
        let mut next = |j: usize| {
            let y = next_grid_time(m, g, &mut y, &mut i);
            if CORRECTED { corrected(m, g, y, i, offsets[j]) } else { y }
        };
        let lo = q * LANES;
        let rows = out.chunks_exact_mut(dim).enumerate();
        // A whole group writes four values per half (fixed-size copies), the last one the
        // pairs it has.
        if n - lo >= LANES {
            for (j, row) in rows {
                let [x_new, v_new] = next(j);
                let (x, v) = row.split_at_mut(n);
                x[lo..lo + LANES].copy_from_slice(&x_new.0);
                v[lo..lo + LANES].copy_from_slice(&v_new.0);
            }
        } else {
            let width = n - lo;
            for (j, row) in rows {
                let [x_new, v_new] = next(j);
                let (x, v) = row.split_at_mut(n);
                x[lo..].copy_from_slice(&x_new.0[..width]);
                v[lo..].copy_from_slice(&v_new.0[..width]);
            }
        }
        g.y = y;
    }
}

/// One spacing of [`propagate`] for one group: the solution `y`, `i` spacings past the
/// anchor, to the next grid time (returned, with `i` counted on).
#[inline(always)]
fn next_grid_time([e, ..]: &PairLanes, g: &GroupState, y: &mut [Lanes; 2], i: &mut Lanes) -> [Lanes; 2] {
    *y = add_lanes(apply_lanes(e, *y), quadratic(*i, &g.f));
    *i = *i + Lanes::splat(1.0);
    *y
}

/// The output `r` off grid time `i` where the solution is `y`: `y + r (L y + p(σ_i))`.
#[inline(always)]
fn corrected([.., block]: &PairLanes, g: &GroupState, y: [Lanes; 2], i: Lanes, r: f64) -> [Lanes; 2] {
    let rate = add_lanes(apply_lanes(block, y), quadratic(i, &g.q));
    lin_lanes(y, Lanes::splat(r), rate)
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
        let same = |a: &Block, b: &Block| {
            let bits = |m: &Block| [m[0][0], m[0][1], m[1][0], m[1][1]].map(f64::to_bits);
            bits(a) == bits(b)
        };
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
    /// So a later time `s + δ` of the same step follows from the state at `s` by
    /// `y ← φ0(δL) y + δ φ1(δL) p(s) + δ² φ2(δL) p′(s) + δ³ φ3(δL) p″`: on an output grid of
    /// spacing `δ`, the φ-functions of `δL` are computed once per distinct block and reused
    /// while the linear part stays the same, instead of those of `θhL` at every output time.
    /// The first output time of a step (or one asked for out of order) is evaluated from the
    /// step's start and anchors a grid `σ + iδ`, `δ` the spacing to the next time; each
    /// later time is reached from the previous grid time, with the forcing polynomial
    /// evaluated at the grid time from the anchor (so no error builds up in it). The times
    /// of a grid `t0 + kΔ` lie a few ulps of `t` off such a grid: a time within `10⁻⁸ δ` of
    /// its grid time `σ_i` is given the first-order correction `r·ẏ = r (L y + p(σ_i))` for
    /// its offset `r = t − σ_i` (error `r²|ÿ|/2`, far below rounding), on the output only;
    /// one farther off moves the anchor to the grid time reached and starts a new spacing
    /// (the cached one, if the time fits it). Every decision depends on the state and the
    /// times in order, not on how they are batched, so
    /// [`interpolate_many`](Integrator::interpolate_many) gives the bits of this function
    /// at each time in turn from the same state. The simulation asks for its output times
    /// through [`interpolate_grid`](Exponential::interpolate_grid) instead, which takes the
    /// grid's exact times and so needs neither the check nor the correction.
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

    /// The extension at the exact grid times `times[0] + j·spacing`: the first from the
    /// step's start, unless the running state of an earlier call in this step sits one
    /// spacing before it (the linear part and, once a grid is set, the spacing being the
    /// same); each later one by one propagation of [`interpolate`](Exponential::interpolate)'s
    /// grid recurrence, with no per-time check and no offset correction. The rows depend
    /// on the times in order, not on how they are batched.
    ///
    /// A time `t` of a grid computed in floating point lies within a few ulps of `t` of the
    /// exact grid time, so its row is off the extension at `t` by the state's change over
    /// those ulps. That is kept below `2⁻³⁸` of the state's change over one spacing: the
    /// grid path is taken only for times within `4096` spacings of zero (an ulp of such a
    /// time is at most `2⁻⁴⁰` of a spacing) whose last one, and the first one when a call
    /// continues the last, lie within `2⁻³⁸` spacings of the grid; otherwise, and when the
    /// last time reaches the step's end or the spacing is not a positive number, this is
    /// [`interpolate_many`](Integrator::interpolate_many) (each time on its own, with its
    /// offset corrected). The times in between must be on the grid (checked in debug
    /// builds). `out` must hold exactly `times.len()` rows.
    fn interpolate_grid(&self, times: &[f64], spacing: f64, out: &mut [f64]) {
        let d = &self.core.state.dense;
        let Some(&last) = times.last() else { return };
        assert_eq!(out.len(), times.len() * d.y1.len(), "interpolate_grid: one row of out per time");
        let span = (times.len() - 1) as f64 * spacing;
        let near = times[0].abs().max(last.abs()) <= GRID_REACH * spacing;
        let fits = spacing.is_finite() && spacing > 0.0 && near && on_exact_grid(last - (times[0] + span), spacing);
        if !(fits && d.t1 > d.t0 && last < d.t1) {
            return self.interpolate_many(times, out);
        }
        debug_assert!(
            times.iter().enumerate().all(|(j, &t)| on_exact_grid(t - (times[0] + j as f64 * spacing), spacing)),
            "interpolate_grid: times off the grid of spacing {spacing}: {times:?}"
        );
        let mut dense = self.exp.dense.borrow_mut();
        self.exp.simd.dispatch(GridOutputs { stepper: self, dense: &mut dense, times, spacing, out });
    }
}

/// How far from zero, in spacings, [`Exponential::interpolate_grid`] takes times on its
/// exact grid: an ulp of a time within `2¹²` spacings is at most `2⁻⁴⁰` of a spacing.
const GRID_REACH: f64 = 4096.0;

/// Whether a time `r` off its exact grid time is within the rounding of a grid computed in
/// floating point within [`GRID_REACH`]: `2⁻³⁸` spacings (a few ulps of the time).
#[inline(always)]
fn on_exact_grid(r: f64, spacing: f64) -> bool {
    r.abs() <= spacing * (1.0 / (1u64 << 38) as f64)
}

/// The arguments of [`Exponential::interpolate_grid`], to run it under the widest
/// instruction set the CPU has.
struct GridOutputs<'a> {
    stepper: &'a Exponential,
    dense: &'a mut Dense,
    times: &'a [f64],
    spacing: f64,
    out: &'a mut [f64],
}

impl pulp::WithSimd for GridOutputs<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let GridOutputs { stepper, dense, times, spacing, out } = self;
        let d = &stepper.core.state.dense;
        let x = &stepper.exp;
        let dim = d.y1.len();
        let (first, last) = (times[0], times[times.len() - 1]);
        // The running state is one spacing before `first`: fresh from the step's start (no
        // grid yet: `count` and `lag` are 0), or on a grid of this spacing and linear part.
        let one_on = (first - dense.s) - (dense.lag + (dense.count + 1.0) * spacing);
        let resumes = dense.step == x.step
            && first > dense.last
            && (!dense.on_grid || (dense.delta == spacing && dense.generation == x.generation))
            && on_exact_grid(one_on, spacing);
        let from = if resumes {
            0
        } else {
            x.dense_from_step_start(dense, d.t0, &d.y0, d.t1 - d.t0, first, &mut out[..dim]);
            1
        };
        dense.last = last;
        if from == times.len() {
            return;
        }
        if !dense.on_grid {
            if !(dense.generation == x.generation && dense.delta == spacing) {
                x.refresh_dense_phis(dense, spacing, dim / 2);
            }
            ExpStages::start_grid(dense);
        }
        propagate::<false>(&dense.lanes, dense.count, &[], dim, &mut dense.groups, &mut out[from * dim..]);
        dense.count += (times.len() - from) as f64;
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
            if !(dense.step == x.step && t > dense.last) {
                x.dense_from_step_start(dense, d.t0, &d.y0, h, t, row);
                continue;
            }
            // Every output time after a step's first: most of them. This one and the
            // following ones on the grid, up to `RUN`, advance together.
            let first = j - 1;
            let mut offsets = [0.0; RUN];
            let m = x.dense_grid(dense, &times[first..times.len().min(first + RUN)], d.t1, &mut offsets, dim / 2);
            j = first + m;
            propagate::<true>(
                &dense.lanes,
                dense.count,
                &offsets[..m],
                dim,
                &mut dense.groups,
                &mut out[first * dim..j * dim],
            );
            dense.count += m as f64;
            dense.last = times[j - 1];
        }
    }
}

impl ExpStages {
    /// How many of `times` (the first after `dense.last`, inside the step) go on the
    /// dense output's grid, each with its offset `r = t − σ_i` from its grid time written
    /// to `offsets`: the times before any that is the step's end `t1` (which takes the
    /// step's own end state) or lies more than `10⁻⁸ δ` off the grid. If the first does
    /// not fit, the anchor moves to the solution's grid time and the spacing becomes the
    /// first time's own (the cached spacing, with its φ-functions, if the first time fits
    /// it). The first time is taken in any case, with its offset: at a spacing so small
    /// that `10⁻⁸ δ` is below the rounding of the offset, even its own spacing may not
    /// fit it.
    fn dense_grid(&self, dense: &mut Dense, times: &[f64], t1: f64, offsets: &mut [f64; RUN], n: usize) -> usize {
        let m = Self::fit(dense, times, t1, offsets);
        if m > 0 {
            return m;
        }
        self.move_anchor(dense, times[0], n);
        let m = Self::fit(dense, times, t1, offsets);
        if m == 0 {
            offsets[0] = Self::offset(dense, times[0], dense.count + 1.0);
        }
        m.max(1)
    }

    /// `t − σ_i`: time `t`'s offset from the grid time `i` spacings past the anchor.
    #[inline(always)]
    fn offset(dense: &Dense, t: f64, i: f64) -> f64 {
        (t - dense.s) - (dense.lag + i * dense.delta)
    }

    /// Whether an offset `r` is on the grid: within `10⁻⁸ δ` (never for `δ ≤ 0`; also false
    /// for a NaN offset).
    #[inline(always)]
    fn on_grid(dense: &Dense, r: f64) -> bool {
        r.abs() <= 1e-8 * dense.delta
    }

    /// The fitting part of [`ExpStages::dense_grid`] (none while the grid is not set, or
    /// when its spacing is not positive: two times fit a positive spacing only in order).
    fn fit(dense: &Dense, times: &[f64], t1: f64, offsets: &mut [f64; RUN]) -> usize {
        if !(dense.on_grid && dense.delta > 0.0) {
            return 0;
        }
        let mut i = dense.count;
        let times = &times[..times.len().min(RUN)];
        for (k, &t) in times.iter().enumerate() {
            i += 1.0;
            let r = Self::offset(dense, t, i);
            if t == t1 || !Self::on_grid(dense, r) {
                return k;
            }
            offsets[k] = r;
        }
        times.len()
    }

    /// Moves the dense output's anchor to its solution's grid time, with the spacing from
    /// there to `t` (see [`ExpStages::dense_grid`]), and sets the grid terms.
    #[cold]
    #[inline(never)]
    fn move_anchor(&self, dense: &mut Dense, t: f64, n: usize) {
        if dense.count > 0.0 {
            for g in &mut dense.groups {
                g.move_anchor(dense.count, dense.delta);
            }
            dense.lag += dense.count * dense.delta;
            dense.count = 0.0;
        }
        // The cached spacing if `t` fits it, by the test `fit` applies.
        let cached_fits = dense.delta > 0.0 && Self::on_grid(dense, Self::offset(dense, t, 1.0));
        if !(dense.generation == self.generation && cached_fits) {
            self.refresh_dense_phis(dense, (t - dense.s) - dense.lag, n);
        }
        Self::start_grid(dense);
    }

    /// Sets the grid terms of the anchor's forcing for the spacing whose φ-functions
    /// `dense.lanes` holds.
    fn start_grid(dense: &mut Dense) {
        for (g, m) in dense.groups.iter_mut().zip(&dense.lanes) {
            g.set_grid(m, dense.delta);
        }
        dense.on_grid = true;
    }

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
        (dense.s, dense.lag, dense.count, dense.last, dense.on_grid) = (t, 0.0, 0.0, t, false);
        // A time outside the step (which the contract excludes: −∞, say) leaves no running
        // state, so that the next time starts afresh from the step's start instead of
        // propagating from a non-finite one.
        dense.step = if (0.0..=1.0).contains(&theta) { self.step } else { 0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ClosedLoop;
    use crate::paper::Fig5Bench;

    #[test]
    fn propagated_outputs_match_the_extension_evaluated_from_the_step_start_at_each_time() {
        // The propagation from one output time to the next (φ-functions of the spacing,
        // the forcing evaluated on the grid, the first-order offset to each time) against
        // the continuous extension evaluated afresh from the step's start at each time
        // (φ-functions of θhL). Both are exact flows of the same extension, so they agree
        // to rounding; 1, 3 and 5 segments give 2, 6 and 10 pairs: one whole group, and
        // groups zero-padded at the end. The start differs per component, so the pairs
        // have distinct blocks. Times go in the simulation's batches and one at a time, on
        // the grid `k·0.01` and on one jittered by up to 4·10⁻¹¹ (within 10⁻⁸ of the
        // spacing: the offsets to the grid times, which an output without its first-order
        // correction would be wrong by, times the rate, ~10⁻¹¹).
        for segments in [1, 3, 5] {
            for (batched, jitter) in [(true, 0.0), (false, 0.0), (true, 2e-11), (false, 2e-11)] {
                let bench = Fig5Bench::new(segments).unwrap();
                let mut sys = ClosedLoop::new(bench.arm(), bench.h_model(), bench.controller()).unwrap();
                let dim = bench.arm().state_dim();
                let y0: Vec<f64> = (0..dim).map(|i| 0.05 * (i as f64 - 2.0)).collect();
                let mut integ = Exponential::new(1e-6, 1e-9).unwrap();
                integ.init(&mut sys, 0.0, &y0).unwrap();
                let (dt, mut k, mut worst, mut checked) = (0.01, 1usize, 0.0f64, 0);
                while integ.t() < 2.0 {
                    integ.step(&mut sys, 2.0).unwrap();
                    let time = |j: usize| j as f64 * dt + jitter * ((j * 7 % 5) as f64 - 2.0);
                    let times: Vec<f64> = (k..).map(time).take_while(|&t| t < integ.t()).collect();
                    k += times.len();
                    let mut out = vec![0.0; times.len() * dim];
                    if batched {
                        integ.interpolate_many(&times, &mut out);
                    } else {
                        for (&t, row) in times.iter().zip(out.chunks_exact_mut(dim)) {
                            integ.interpolate(t, row);
                        }
                    }
                    let d = &integ.core.state.dense;
                    let mut fresh = Dense::default();
                    fresh.groups.resize((dim / 2).div_ceil(LANES), GroupState::default());
                    let mut direct = vec![0.0; dim];
                    for (&t, row) in times.iter().zip(out.chunks_exact(dim)) {
                        integ.exp.dense_from_step_start(&mut fresh, d.t0, &d.y0, d.t1 - d.t0, t, &mut direct);
                        let scale = direct.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                        worst =
                            worst.max(row.iter().zip(&direct).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale);
                        checked += 1;
                    }
                }
                let case = format!("{segments} segments, batched {batched}, jitter {jitter:e}");
                eprintln!("{case}: {checked} times, largest difference {worst:e}");
                assert!(checked > 150, "{case}: only {checked} outputs");
                assert!(worst <= 1e-13, "{case}: difference {worst:e}");
            }
        }
    }
}
