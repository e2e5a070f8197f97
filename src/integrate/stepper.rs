//! The stepping core every native integrator shares: the stepping mode, the start of a run
//! (`f(t0, y0)`, the finiteness check, Hairer's first step) and the fixed or adaptive
//! driving of one step (propose, attempt, test, accept or reject). A method only supplies
//! its stages through [`Stages`], as diffsol's explicit and SDIRK solvers share one RK core.

use crate::error::{FailureKind, IntegrationError};
use crate::integrate::step_size::{StepSizer, fixed_step};
use crate::integrate::{HermiteStep, OdeSystem, Stats, StepControl, Tolerance, all_finite};

/// How a native integrator chooses its steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Mode {
    /// Steps of `dt` (the last one cut to land on `t_stop`); no error estimate.
    Fixed { dt: f64 },
    /// Steps chosen by an error estimate under `StepControl`.
    Adaptive(StepControl),
}

/// What a method works on during a step: the last accepted step (its end `(t1, y1, f1)`
/// is where the next attempt starts), the attempted end state, and the work counters.
#[derive(Debug, Clone, Default)]
pub(crate) struct StepState {
    pub dense: HermiteStep,
    /// The attempted step's end state, written by [`Stages::attempt`].
    pub y_new: Vec<f64>,
    pub stats: Stats,
}

/// One method's stages: everything that differs between native integrators.
pub(crate) trait Stages {
    /// Order of the error estimate: the step-size exponent is `1/(q + 1)`, and Hairer's
    /// first step uses it.
    fn error_order(&self) -> u32;

    /// Sizes the method's work space for `sys` with `y` of length `n`, and refuses a system
    /// that lacks structure the method needs. Runs first in every `init`.
    ///
    /// # Errors
    /// [`FailureKind::StructureMismatch`] (or another kind) at `t0`.
    fn prepare(&mut self, sys: &mut dyn OdeSystem, t0: f64, n: usize) -> Result<(), IntegrationError>;

    /// Work done once per step before its first attempt (an implicit method's Jacobian).
    fn begin_step(&mut self, _sys: &mut dyn OdeSystem, _state: &mut StepState) {}

    /// Attempts a step of size `h` from `(dense.t1, dense.y1)` with `dense.f1 = f(t1, y1)`,
    /// writing the end state into `y_new`. With a `tolerance` (adaptive mode) it returns the
    /// scaled error of the attempt; without one, any value (fixed mode). `None` when the
    /// attempt failed before an error was known (Newton did not converge).
    fn attempt(
        &mut self,
        sys: &mut dyn OdeSystem,
        state: &mut StepState,
        h: f64,
        tolerance: Option<&Tolerance>,
    ) -> Option<f64>;

    /// After an accepted attempt has become the current step (`dense.y1` holds the new
    /// state, `dense.t1` its time): writes `f(t1, y1)` into `dense.f1`, by evaluation or
    /// from a stage that already holds it (FSAL).
    fn end_slope(&mut self, sys: &mut dyn OdeSystem, state: &mut StepState);
}

/// The mode, the last step and the step-size state of a native integrator.
#[derive(Debug, Clone)]
pub(crate) struct Stepper {
    pub mode: Mode,
    pub state: StepState,
    pub sizer: StepSizer,
    /// Scratch for `f(t0, y0)` and Hairer's first step.
    work: Vec<f64>,
}

impl Stepper {
    pub fn new(mode: Mode) -> Self {
        Stepper { mode, state: StepState::default(), sizer: StepSizer::default(), work: Vec::new() }
    }

    /// The integrator's `init`: prepares the method, evaluates and checks `f(t0, y0)`, places
    /// the dense output at `t0` and, for an adaptive run that has no step size yet, picks the
    /// first step. A restart (a sampled controller restarts at every sample) keeps the step
    /// size the run had reached.
    pub fn init(
        &mut self,
        method: &mut impl Stages,
        sys: &mut dyn OdeSystem,
        t0: f64,
        y0: &[f64],
    ) -> Result<(), IntegrationError> {
        let n = y0.len();
        method.prepare(sys, t0, n)?;
        let state = &mut self.state;
        state.y_new.resize(n, 0.0);
        self.work.resize(n, 0.0);
        sys.rhs(t0, y0, &mut self.work);
        state.stats.rhs_evals += 1;
        if !all_finite(y0) || !all_finite(&self.work) {
            return Err(IntegrationError { t: t0, kind: FailureKind::NonFiniteState });
        }
        state.dense.reset(t0, y0, &self.work);
        self.sizer.restart();
        if let Mode::Adaptive(control) = self.mode {
            if self.sizer.needs_initial_step() {
                let d = &state.dense;
                let q = method.error_order();
                self.sizer.h =
                    control.initial_step(sys, t0, &d.y1, &d.f1, q, f64::INFINITY, &mut state.y_new, &mut self.work);
                state.stats.rhs_evals += u64::from(control.first_step.is_none());
            }
        }
        Ok(())
    }

    /// The integrator's `step`: one accepted step, not beyond `t_stop`.
    pub fn step(
        &mut self,
        method: &mut impl Stages,
        sys: &mut dyn OdeSystem,
        t_stop: f64,
    ) -> Result<(), IntegrationError> {
        let t = self.state.dense.t1;
        method.begin_step(sys, &mut self.state);
        match self.mode {
            Mode::Fixed { dt } => {
                let (h, t_new) = fixed_step(t, dt, t_stop)?;
                if method.attempt(sys, &mut self.state, h, None).is_none() {
                    return Err(IntegrationError { t, kind: FailureKind::NewtonFailure });
                }
                if !all_finite(&self.state.y_new) {
                    return Err(IntegrationError { t, kind: FailureKind::NonFiniteState });
                }
                self.accept(method, sys, t_new);
                Ok(())
            }
            Mode::Adaptive(control) => loop {
                let (h, t_new) = self.sizer.propose(&control, t, t_stop)?;
                let q = method.error_order();
                let Some(norm) = method.attempt(sys, &mut self.state, h, Some(&control.tolerance)) else {
                    self.state.stats.rejected_steps += 1;
                    self.sizer.failed(h);
                    continue;
                };
                if norm.is_finite() && norm <= 1.0 {
                    self.sizer.accepted(&control, h, norm, q);
                    self.accept(method, sys, t_new);
                    return Ok(());
                }
                self.state.stats.rejected_steps += 1;
                self.sizer.rejected(&control, h, norm, q);
            },
        }
    }

    /// Makes the attempted step the current one.
    fn accept(&mut self, method: &mut impl Stages, sys: &mut dyn OdeSystem, t_new: f64) {
        let state = &mut self.state;
        state.dense.advance();
        state.dense.t1 = t_new;
        std::mem::swap(&mut state.dense.y1, &mut state.y_new);
        method.end_slope(sys, state);
        state.stats.accepted_steps += 1;
    }

    pub fn t(&self) -> f64 {
        self.state.dense.t1
    }

    pub fn y(&self) -> &[f64] {
        &self.state.dense.y1
    }

    pub fn stats(&self) -> Stats {
        self.state.stats
    }
}

/// The [`Integrator`](crate::integrate::Integrator) methods every native integrator forwards
/// to its [`Stepper`] (the field `core`) and its [`Stages`] (the field named by the
/// argument): `init`, `step`, `t`, `y` and `stats`. Only `name` and `interpolate` differ
/// between methods, so only they are written out.
macro_rules! forward_to_stepper {
    ($stages:ident) => {
        fn init(
            &mut self,
            sys: &mut dyn $crate::integrate::OdeSystem,
            t0: f64,
            y0: &[f64],
        ) -> Result<(), $crate::error::IntegrationError> {
            self.core.init(&mut self.$stages, sys, t0, y0)
        }

        fn step(
            &mut self,
            sys: &mut dyn $crate::integrate::OdeSystem,
            t_stop: f64,
        ) -> Result<(), $crate::error::IntegrationError> {
            self.core.step(&mut self.$stages, sys, t_stop)
        }

        fn t(&self) -> f64 {
            self.core.t()
        }

        fn y(&self) -> &[f64] {
            self.core.y()
        }

        fn stats(&self) -> $crate::integrate::Stats {
            self.core.stats()
        }
    };
}
pub(crate) use forward_to_stepper;
