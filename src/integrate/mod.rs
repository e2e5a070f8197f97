//! Time integrators behind one trait.
//!
//! | integrator | kind | order | step |
//! |---|---|---|---|
//! | [`ExplicitRk::rk4`] | classical Runge–Kutta | 4 | fixed |
//! | [`ExplicitRk::dopri5`] | Dormand–Prince 5(4), FSAL | 5 | adaptive |
//! | [`ExplicitRk::dopri5_fixed`] | Dormand–Prince 5 | 5 | fixed |
//! | [`ExplicitRk::dop853`] | Dormand–Prince 8(5,3), FSAL | 8 | adaptive (or `dop853_fixed`) |
//! | [`SemiImplicitEuler`] | symplectic Euler for `ẍ = a(x, ẋ)` | 1 | fixed |
//! | [`Sdirk4`] | L-stable SDIRK, Hairer–Wanner, Newton + faer LU | 4 | adaptive or fixed |
//! | [`Exponential`] | exponential RK (Krogstad), exact on a known linear part | 4 | adaptive or fixed |
//! | [`OdeSolversDopri5`] | adapter to the `ode_solvers` crate | 5 | adaptive |
//!
//! An [`Integrator`] advances an [`OdeSystem`] one step at a time and owns its state, like
//! argmin's solvers; the [`Simulation`](crate::Simulation) owns the loop. Every integrator
//! keeps [`Stats`]. Implement the trait to plug in your own.
//!
//! None of the native integrators runs a stiffness heuristic: a long run of the paper's
//! closed loop, which sits near the explicit stability edge, is never aborted for it.

mod adapter;
mod explicit;
mod exponential;
mod lanes;
mod linear;
mod phi;
mod sdirk;
mod step_size;
mod stepper;
mod symplectic;
mod tableau;

pub use adapter::OdeSolversDopri5;
pub use explicit::ExplicitRk;
pub use exponential::{Exponential, Linearisation};
pub use sdirk::Sdirk4;
pub use step_size::{StepControl, Tolerance};
pub use symplectic::SemiImplicitEuler;
pub use tableau::Tableau;

use serde::{Deserialize, Serialize};

use crate::error::IntegrationError;

/// A first-order system `ẏ = f(t, y)`.
///
/// The right-hand side is in place (`dy` is overwritten) and takes `&mut self` so a system
/// can keep scratch buffers: nothing needs to allocate inside a step.
pub trait OdeSystem {
    /// Length of `y`.
    fn dim(&self) -> usize;

    /// Writes `f(t, y)` into `dy`.
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]);

    /// `Some(n)` when `y = (x, v)` with `x, v` of length `n = dim/2` and `ẋ = v`: the
    /// structure [`SemiImplicitEuler`] needs. `None` by default.
    fn second_order_split(&self) -> Option<usize> {
        None
    }

    /// A known linear part `L` of the right-hand side, `f(t, y) = L y + g(t, y)`, which an
    /// exponential integrator ([`Exponential`]) treats exactly. `None` by default.
    ///
    /// `L` is block diagonal in the layout `y = (x, v)`, `n = dim/2`: block `k` is the 2×2
    /// matrix (row major) acting on the pair `(x_k, v_k) = (y[k], y[n + k])`. Return one
    /// block when every pair shares it, else `n` blocks. Any `L` gives a correct method;
    /// the closer `L` is to the Jacobian of `f`, the larger the steps.
    fn linear_part(&self) -> Option<&[Block]> {
        None
    }

    /// The Jacobian of `f` at `(t, y)` in the block structure of
    /// [`linear_part`](OdeSystem::linear_part), written into `jac` (`n` blocks), when `f` is
    /// blockwise (the rate of each pair depends only on that pair). Returns `false`, the
    /// default, when the system cannot provide it. An exponential integrator can refresh
    /// its linear part from it at every step (exponential Rosenbrock-type), so that only the
    /// second-order remainder of `f` is treated explicitly.
    fn jacobian_blocks(&mut self, _t: f64, _y: &[f64], _jac: &mut [Block]) -> bool {
        false
    }

    /// The system as [`PairLocal`] when its right-hand side is local to pairs, so an
    /// explicit Runge–Kutta method can take a cache-sized block of pairs through all its
    /// stages before the next block. `None`, the default: the method works on whole vectors.
    fn pair_local(&mut self) -> Option<&mut dyn PairLocal> {
        None
    }
}

/// One step of length `h` of `integrator` on the linear pair `ẏ = M y`, `y = (x, v)`, as
/// the matrix `Φ` with `y1 = Φ y0` (one step from each unit vector; `None` when a step
/// fails): the method's one-step map on a linear 2×2 system, which decides whether its
/// steps grow or shrink that system's error.
pub fn one_step_map(integrator: &mut dyn Integrator, m: &Block, h: f64) -> Option<Block> {
    let mut sys = LinearPair(*m);
    let mut phi = [[0.0; 2]; 2];
    for j in 0..2 {
        let mut y0 = [0.0; 2];
        y0[j] = 1.0;
        integrator.init(&mut sys, 0.0, &y0).ok()?;
        integrator.step(&mut sys, h).ok()?;
        let y1 = integrator.y();
        (phi[0][j], phi[1][j]) = (y1[0], y1[1]);
    }
    Some(phi)
}

/// `ẏ = M y` on one pair `(x, v)`.
struct LinearPair(Block);

impl OdeSystem for LinearPair {
    fn dim(&self) -> usize {
        2
    }

    fn rhs(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) {
        let m = &self.0;
        (dy[0], dy[1]) = (m[0][0] * y[0] + m[0][1] * y[1], m[1][0] * y[0] + m[1][1] * y[1]);
    }

    fn second_order_split(&self) -> Option<usize> {
        // `ẋ = v` only when the block's first row is `(0, 1)`.
        (self.0[0] == [0.0, 1.0]).then_some(1)
    }

    fn linear_part(&self) -> Option<&[Block]> {
        Some(std::slice::from_ref(&self.0))
    }
}

/// A right-hand side local to pairs: with `n = dim/2`, the rates of pair `k`,
/// `(dy[k], dy[n + k])`, depend only on `t` and `(y[k], y[n + k])`.
///
/// [`ExplicitRk`] then evaluates each block of [`block`](PairLocal::block) pairs through
/// all its stages, then the solution and error estimate of those pairs, before moving to
/// the next block: at large N the stage vectors of one block stay in cache instead of
/// every stage streaming every vector through memory. Every component sees the same
/// operations in the same order as with whole-vector stages, so results are bit-identical
/// (tested); the error norm is taken over the whole step afterwards, as before.
pub trait PairLocal {
    /// The block size in pairs (> 0). Blocks start at multiples of it; the last one ends
    /// at `n`.
    fn block(&self) -> usize;

    /// Writes the rates of pairs `pairs` only, `dy[k]` and `dy[n + k]` for `k` in
    /// `pairs`, reading only those pairs of `y` (`pairs.start` is a multiple of
    /// [`block`](PairLocal::block); `pairs.end` is one, or `n`). Equal, component for
    /// component, to [`OdeSystem::rhs`].
    fn rhs_pairs(&mut self, t: f64, y: &[f64], dy: &mut [f64], pairs: std::ops::Range<usize>);
}

/// A 2×2 block of a linear part, row major: `[[∂ẋ/∂x, ∂ẋ/∂v], [∂v̇/∂x, ∂v̇/∂v]]` for one
/// pair (see [`OdeSystem::linear_part`]).
pub type Block = [[f64; 2]; 2];

impl<S: OdeSystem + ?Sized> OdeSystem for &mut S {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) {
        (**self).rhs(t, y, dy)
    }
    fn second_order_split(&self) -> Option<usize> {
        (**self).second_order_split()
    }
    fn linear_part(&self) -> Option<&[Block]> {
        (**self).linear_part()
    }
    fn jacobian_blocks(&mut self, t: f64, y: &[f64], jac: &mut [Block]) -> bool {
        (**self).jacobian_blocks(t, y, jac)
    }
    fn pair_local(&mut self) -> Option<&mut dyn PairLocal> {
        (**self).pair_local()
    }
}

/// Work counters of a run. Counters accumulate over the integrator's lifetime (also across
/// [`Integrator::init`] calls, which a sampled controller triggers at every sample).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stats {
    /// Right-hand-side evaluations, including those spent on Jacobians.
    pub rhs_evals: u64,
    /// Accepted steps.
    pub accepted_steps: u64,
    /// Rejected steps (error test failed, or Newton failed to converge).
    pub rejected_steps: u64,
    /// Jacobian evaluations (implicit methods).
    pub jacobian_evals: u64,
    /// LU factorisations (implicit methods).
    pub lu_decompositions: u64,
    /// Newton iterations over all stages (implicit methods).
    pub newton_iterations: u64,
}

impl std::ops::AddAssign for Stats {
    fn add_assign(&mut self, o: Stats) {
        self.rhs_evals += o.rhs_evals;
        self.accepted_steps += o.accepted_steps;
        self.rejected_steps += o.rejected_steps;
        self.jacobian_evals += o.jacobian_evals;
        self.lu_decompositions += o.lu_decompositions;
        self.newton_iterations += o.newton_iterations;
    }
}

/// A one-step time integrator.
///
/// Protocol: [`init`](Integrator::init) once at `t0`, then [`step`](Integrator::step)
/// repeatedly; each call advances by one accepted step that never passes `t_stop`, and
/// lands on it exactly when the step reaches it. Between the previous and the current time,
/// [`interpolate`](Integrator::interpolate) gives the dense output.
pub trait Integrator {
    /// A short name (`"dopri5"`, `"rk4"`, …).
    fn name(&self) -> &str;

    /// Starts (or restarts) at `(t0, y0)`. Allocates work space sized for `sys`.
    ///
    /// # Errors
    /// [`IntegrationError`] if `y0` or `f(t0, y0)` is not finite, or `sys` lacks structure
    /// the method needs.
    fn init(&mut self, sys: &mut dyn OdeSystem, t0: f64, y0: &[f64]) -> Result<(), IntegrationError>;

    /// Advances by one accepted step, not beyond `t_stop`.
    ///
    /// # Errors
    /// [`IntegrationError`] on a non-finite state, step-size underflow or the step limit.
    fn step(&mut self, sys: &mut dyn OdeSystem, t_stop: f64) -> Result<(), IntegrationError>;

    /// The current time.
    fn t(&self) -> f64;

    /// The current state.
    fn y(&self) -> &[f64];

    /// Writes the state at `t`, which must lie in the last step `[t_prev, t]`, into `out`.
    /// A tableau with its own continuous extension uses it (Dormand–Prince 5(4): Shampine's
    /// fourth-order extension); the other native integrators interpolate the step's end
    /// points and derivatives by cubic Hermite (third order locally, error below the
    /// step's own for the tolerances used).
    fn interpolate(&self, t: f64, out: &mut [f64]);

    /// [`interpolate`](Integrator::interpolate) at each of `times` (increasing, all in the
    /// last step) in turn, the states one after another in `out`, which must hold exactly
    /// `times.len()` rows of the state's length (an implementation may panic otherwise, as
    /// `interpolate` does for a wrong `out`), with the same bits. A method whose successive
    /// output times share work overrides it to do them in one pass (the exponential
    /// method's propagation).
    fn interpolate_many(&self, times: &[f64], out: &mut [f64]) {
        let dim = self.y().len();
        for (&t, o) in times.iter().zip(out.chunks_exact_mut(dim)) {
            self.interpolate(t, o);
        }
    }

    /// The dense output at `times`, consecutive times of an arithmetic grid of spacing
    /// `spacing` (`times[j] = times[0] + j·spacing` up to the rounding of each time, as a
    /// grid `t0 + kΔ` computed in floating point gives them; increasing, all in the last
    /// step), the states one after another in `out` as for
    /// [`interpolate_many`](Integrator::interpolate_many).
    ///
    /// A method may evaluate at the grid's exact times `times[0] + j·spacing` instead of at
    /// each rounded `times[j]`: the rows then differ from `interpolate`'s by the state's
    /// change over a few ulps of `t`. The exponential method does where that is below
    /// `2⁻³⁸` of the state's change over one spacing (times within 4096 spacings of zero),
    /// so that moving from one output time to the next is one propagation with no per-time
    /// check or correction ([`Exponential::interpolate_grid`]). The default is
    /// `interpolate_many`. The simulation asks for a step's output times this way.
    fn interpolate_grid(&self, times: &[f64], spacing: f64, out: &mut [f64]) {
        let _ = spacing;
        self.interpolate_many(times, out);
    }

    /// `false` for integrators without dense output: the simulation then makes every
    /// output time a step end (`t_stop`).
    fn has_dense_output(&self) -> bool {
        true
    }

    /// Work counters so far.
    fn stats(&self) -> Stats;
}

impl<I: Integrator + ?Sized> Integrator for Box<I> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn init(&mut self, sys: &mut dyn OdeSystem, t0: f64, y0: &[f64]) -> Result<(), IntegrationError> {
        (**self).init(sys, t0, y0)
    }
    fn step(&mut self, sys: &mut dyn OdeSystem, t_stop: f64) -> Result<(), IntegrationError> {
        (**self).step(sys, t_stop)
    }
    fn t(&self) -> f64 {
        (**self).t()
    }
    fn y(&self) -> &[f64] {
        (**self).y()
    }
    fn interpolate(&self, t: f64, out: &mut [f64]) {
        (**self).interpolate(t, out)
    }
    fn interpolate_many(&self, times: &[f64], out: &mut [f64]) {
        (**self).interpolate_many(times, out)
    }
    fn interpolate_grid(&self, times: &[f64], spacing: f64, out: &mut [f64]) {
        (**self).interpolate_grid(times, spacing, out)
    }
    fn has_dense_output(&self) -> bool {
        (**self).has_dense_output()
    }
    fn stats(&self) -> Stats {
        (**self).stats()
    }
}

/// The last accepted step's end points and derivatives, for cubic Hermite dense output.
#[derive(Debug, Clone, Default)]
pub(crate) struct HermiteStep {
    pub t0: f64,
    pub y0: Vec<f64>,
    pub f0: Vec<f64>,
    pub t1: f64,
    pub y1: Vec<f64>,
    pub f1: Vec<f64>,
}

impl HermiteStep {
    /// Resizes to `n` and places both ends at `(t, y, f)`.
    pub fn reset(&mut self, t: f64, y: &[f64], f: &[f64]) {
        self.t0 = t;
        self.t1 = t;
        for v in [&mut self.y0, &mut self.y1] {
            v.clear();
            v.extend_from_slice(y);
        }
        for v in [&mut self.f0, &mut self.f1] {
            v.clear();
            v.extend_from_slice(f);
        }
    }

    /// Moves the current end to the start, ready to write a new end in `y1`, `f1`.
    pub fn advance(&mut self) {
        self.t0 = self.t1;
        std::mem::swap(&mut self.y0, &mut self.y1);
        std::mem::swap(&mut self.f0, &mut self.f1);
    }

    /// The cubic Hermite interpolant at `t ∈ [t0, t1]`.
    pub fn eval(&self, t: f64, out: &mut [f64]) {
        hermite((self.t0, &self.y0, &self.f0), (self.t1, &self.y1, &self.f1), t, out);
    }
}

/// The cubic Hermite interpolant through `(t0, y0, f0)` and `(t1, y1, f1)` at `t`.
pub(crate) fn hermite(start: (f64, &[f64], &[f64]), end: (f64, &[f64], &[f64]), t: f64, out: &mut [f64]) {
    let ((t0, y0, f0), (t1, y1, f1)) = (start, end);
    let h = t1 - t0;
    if h == 0.0 {
        out.copy_from_slice(y1);
        return;
    }
    let s = (t - t0) / h;
    let (s2, s3) = (s * s, s * s * s);
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    for i in 0..out.len() {
        out[i] = h00 * y0[i] + h * h10 * f0[i] + h01 * y1[i] + h * h11 * f1[i];
    }
}

/// Whether every entry is finite.
pub(crate) fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}
