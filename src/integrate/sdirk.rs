//! An L-stable, singly diagonally implicit Runge–Kutta method for stiff arms.

use crate::error::{FailureKind, IntegrationError, Result, require_positive};
use crate::integrate::linear::DenseLu;
use crate::integrate::step_size::{StepSizer, fixed_step};
use crate::integrate::{HermiteStep, Integrator, OdeSystem, Stats, StepControl, Tolerance, all_finite};

const GAMMA: f64 = 0.25;
const STAGES: usize = 5;
const C: [f64; STAGES] = [0.25, 0.75, 11.0 / 20.0, 0.5, 1.0];
const A: [[f64; 4]; STAGES] = [
    [0.0, 0.0, 0.0, 0.0],
    [0.5, 0.0, 0.0, 0.0],
    [17.0 / 50.0, -1.0 / 25.0, 0.0, 0.0],
    [371.0 / 1360.0, -137.0 / 2720.0, 15.0 / 544.0, 0.0],
    [25.0 / 24.0, -49.0 / 48.0, 125.0 / 16.0, -85.0 / 12.0],
];
const B: [f64; STAGES] = [25.0 / 24.0, -49.0 / 48.0, 125.0 / 16.0, -85.0 / 12.0, 0.25];
const B_HAT: [f64; STAGES] = [59.0 / 48.0, -17.0 / 96.0, 225.0 / 32.0, -85.0 / 12.0, 0.0];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Fixed { dt: f64 },
    Adaptive(StepControl),
}

/// Hairer & Wanner's SDIRK4 (*Solving ODEs II*, Table IV.6.5): five stages with the same
/// diagonal `γ = 1/4`, order 4, embedded order 3, L-stable and stiffly accurate. For stiff
/// arms (small `I_p`, large gains) whose fast modes would force an explicit method to tiny
/// steps.
///
/// Every stage solves `K_i = f(t + c_i h, y + h Σ_{j<i} a_ij K_j + hγ K_i)` by simplified
/// Newton with the matrix `I − hγJ`; because γ is the same for every stage, one LU
/// factorisation (faer, partial pivoting, no allocation in the step) serves all five.
/// Newton stops when `θ/(1 − θ)·‖Δ‖` is below a fraction of the error budget, `θ` the
/// observed contraction rate, and the attempt is retried at half the step when `θ ≥ 1`.
/// `J` is a forward-difference Jacobian taken once per step (`dim` evaluations) around the
/// exact slope `f(t_n, y_n)`, evaluated once per accepted step (the last stage's slope is
/// only as accurate as Newton, and its residual divided by the difference increment would
/// swamp `J`). The error
/// estimate is filtered through `(I − hγJ)⁻¹` (Hairer & Wanner IV.8) so that it stays
/// bounded on stiff components.
///
/// The Jacobian is dense, so memory and factorisation grow as `O(dim²)` and `O(dim³)`:
/// the method is meant for stiff arms of moderate `N`.
#[derive(Debug, Clone)]
pub struct Sdirk4 {
    mode: Mode,
    newton_tol: f64,
    max_newton: u32,
    dense: HermiteStep,
    jac: Vec<f64>,
    jac_fresh: bool,
    lu: Option<DenseLu>,
    k: [Vec<f64>; STAGES],
    base: Vec<f64>,
    z: Vec<f64>,
    r: Vec<f64>,
    y_new: Vec<f64>,
    err: Vec<f64>,
    sizer: StepSizer,
    stats: Stats,
}

impl Sdirk4 {
    /// Adaptive steps with tolerances `rtol`, `atol`.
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

    /// A fixed step `dt` (for order studies); Newton iterates to near round-off.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `dt` is finite and > 0.
    pub fn fixed(dt: f64) -> Result<Self> {
        require_positive("dt", dt)?;
        Ok(Self::with_mode(Mode::Fixed { dt }))
    }

    fn with_mode(mode: Mode) -> Self {
        Sdirk4 {
            mode,
            newton_tol: match mode {
                Mode::Fixed { .. } => 1e-12,
                Mode::Adaptive(_) => 0.03,
            },
            max_newton: match mode {
                Mode::Fixed { .. } => 20,
                Mode::Adaptive(_) => 7,
            },
            dense: HermiteStep::default(),
            jac: Vec::new(),
            jac_fresh: false,
            lu: None,
            k: Default::default(),
            base: Vec::new(),
            z: Vec::new(),
            r: Vec::new(),
            y_new: Vec::new(),
            err: Vec::new(),
            sizer: StepSizer::default(),
            stats: Stats::default(),
        }
    }

    /// Size of a Newton correction: the scaled RMS norm in adaptive mode (converged below
    /// `0.03`, a fraction of the step's error budget), a relative max-norm in fixed mode.
    fn correction_norm(&self, dz: &[f64]) -> f64 {
        match self.mode {
            Mode::Adaptive(c) => c.tolerance.error_norm(dz, &self.z, &self.z),
            Mode::Fixed { .. } => dz.iter().zip(&self.z).map(|(d, z)| d.abs() / (1.0 + z.abs())).fold(0.0, f64::max),
        }
    }

    /// Forward-difference Jacobian at the current point, column-major in `self.jac`.
    fn evaluate_jacobian(&mut self, sys: &mut dyn OdeSystem) {
        let n = self.dense.y1.len();
        let t = self.dense.t1;
        self.z.copy_from_slice(&self.dense.y1);
        for j in 0..n {
            let saved = self.z[j];
            let delta = f64::EPSILON.sqrt() * saved.abs().max(1e-3);
            self.z[j] = saved + delta;
            sys.rhs(t, &self.z, &mut self.r);
            self.z[j] = saved;
            let col = &mut self.jac[j * n..(j + 1) * n];
            for i in 0..n {
                col[i] = (self.r[i] - self.dense.f1[i]) / delta;
            }
        }
        self.stats.rhs_evals += n as u64;
        self.stats.jacobian_evals += 1;
        self.jac_fresh = true;
    }

    /// One attempt of size `h`. `Ok(false)` when Newton failed to converge.
    fn attempt(&mut self, sys: &mut dyn OdeSystem, h: f64) -> bool {
        let n = self.dense.y1.len();
        let t = self.dense.t1;
        let Some(lu) = self.lu.as_mut() else { return false };
        {
            let mut m = lu.matrix_mut();
            for j in 0..n {
                for i in 0..n {
                    let id = if i == j { 1.0 } else { 0.0 };
                    m[(i, j)] = id - h * GAMMA * self.jac[j * n + i];
                }
            }
        }
        self.stats.lu_decompositions += 1;
        if !lu.factor() {
            return false;
        }
        for i in 0..STAGES {
            for m in 0..n {
                let mut acc = 0.0;
                for j in 0..i {
                    acc += A[i][j] * self.k[j][m];
                }
                self.base[m] = self.dense.y1[m] + h * acc;
            }
            // Start from the previous stage's slope (the step's initial slope for stage 0).
            let (prev, cur) = self.k.split_at_mut(i);
            cur[0].copy_from_slice(if i == 0 { &self.dense.f1 } else { &prev[i - 1] });
            let mut converged = false;
            let mut last = f64::INFINITY;
            for iteration in 0..self.max_newton {
                for m in 0..n {
                    self.z[m] = self.base[m] + h * GAMMA * self.k[i][m];
                }
                sys.rhs(t + C[i] * h, &self.z, &mut self.r);
                self.stats.rhs_evals += 1;
                self.stats.newton_iterations += 1;
                for m in 0..n {
                    self.r[m] -= self.k[i][m];
                }
                let Some(lu) = self.lu.as_mut() else { return false };
                lu.solve(&mut self.r);
                for m in 0..n {
                    self.k[i][m] += self.r[m];
                    self.r[m] *= h * GAMMA;
                }
                let size = self.correction_norm(&self.r);
                if !size.is_finite() {
                    return false;
                }
                // The distance to the stage's solution is about θ/(1 − θ) times the last
                // correction, θ the observed contraction rate (Hairer & Wanner IV.8): a
                // small correction alone is not convergence when θ is close to 1.
                let converged_now = if iteration == 0 {
                    size <= 1e-2 * self.newton_tol
                } else {
                    let theta = size / last;
                    if theta >= 1.0 {
                        return false;
                    }
                    theta / (1.0 - theta) * size <= self.newton_tol
                };
                last = size;
                if converged_now {
                    converged = true;
                    break;
                }
            }
            if !converged {
                return false;
            }
        }
        for m in 0..n {
            let (mut acc, mut err) = (0.0, 0.0);
            for j in 0..STAGES {
                acc += B[j] * self.k[j][m];
                err += (B[j] - B_HAT[j]) * self.k[j][m];
            }
            self.y_new[m] = self.dense.y1[m] + h * acc;
            self.err[m] = h * err;
        }
        if let Some(lu) = self.lu.as_mut() {
            lu.solve(&mut self.err);
        }
        true
    }

    fn accept(&mut self, sys: &mut dyn OdeSystem, t_new: f64) {
        self.dense.advance();
        self.dense.t1 = t_new;
        std::mem::swap(&mut self.dense.y1, &mut self.y_new);
        // The method is stiffly accurate (y_new is the last stage), so K_5 ≈ f(y_new), but
        // only to the Newton tolerance. The forward-difference Jacobian divides
        // f(y + δ) − f(y) by δ ≈ 1e-8·|y|: a base slope off by the Newton residual would
        // put residual/δ into every column (the cause of wrong solutions at loose
        // tolerances, error 1e0–1e4 on fig5-bench at rtol ≥ 1e-5). One exact evaluation.
        sys.rhs(t_new, &self.dense.y1, &mut self.dense.f1);
        self.stats.rhs_evals += 1;
        self.jac_fresh = false;
        self.stats.accepted_steps += 1;
    }
}

impl Integrator for Sdirk4 {
    fn name(&self) -> &str {
        match self.mode {
            Mode::Fixed { .. } => "sdirk4-fixed",
            Mode::Adaptive(_) => "sdirk4",
        }
    }

    fn init(&mut self, sys: &mut dyn OdeSystem, t0: f64, y0: &[f64]) -> Result<(), IntegrationError> {
        let n = y0.len();
        for v in self.k.iter_mut().chain([&mut self.base, &mut self.z, &mut self.r, &mut self.y_new, &mut self.err]) {
            v.resize(n, 0.0);
        }
        self.jac.resize(n * n, 0.0);
        if self.lu.as_ref().is_none_or(|lu| lu.dim() != n) {
            self.lu = Some(DenseLu::new(n));
        }
        let mut f0 = vec![0.0; n];
        sys.rhs(t0, y0, &mut f0);
        self.stats.rhs_evals += 1;
        if !all_finite(y0) || !all_finite(&f0) {
            return Err(IntegrationError { t: t0, kind: FailureKind::NonFiniteState });
        }
        self.dense.reset(t0, y0, &f0);
        self.jac_fresh = false;
        self.sizer.restart();
        if let Mode::Adaptive(control) = self.mode {
            if self.sizer.needs_initial_step() {
                self.sizer.h = control.initial_step(sys, t0, y0, &f0, 3, f64::INFINITY, &mut self.z, &mut self.r);
                self.stats.rhs_evals += u64::from(control.first_step.is_none());
            }
        }
        Ok(())
    }

    fn step(&mut self, sys: &mut dyn OdeSystem, t_stop: f64) -> Result<(), IntegrationError> {
        let t = self.dense.t1;
        if !self.jac_fresh {
            self.evaluate_jacobian(sys);
        }
        match self.mode {
            Mode::Fixed { dt } => {
                let (h, t_new) = fixed_step(t, dt, t_stop)?;
                if !self.attempt(sys, h) {
                    return Err(IntegrationError { t, kind: FailureKind::NewtonFailure });
                }
                if !all_finite(&self.y_new) {
                    return Err(IntegrationError { t, kind: FailureKind::NonFiniteState });
                }
                self.accept(sys, t_new);
                Ok(())
            }
            Mode::Adaptive(control) => loop {
                let (h, t_new) = self.sizer.propose(&control, t, t_stop)?;
                if !self.attempt(sys, h) {
                    self.stats.rejected_steps += 1;
                    self.sizer.failed(h);
                    continue;
                }
                let norm = control.tolerance.error_norm(&self.err, &self.dense.y1, &self.y_new);
                if norm.is_finite() && norm <= 1.0 {
                    self.sizer.accepted(&control, h, norm, 3);
                    self.accept(sys, t_new);
                    return Ok(());
                }
                self.stats.rejected_steps += 1;
                self.sizer.rejected(&control, h, norm, 3);
            },
        }
    }

    fn t(&self) -> f64 {
        self.dense.t1
    }

    fn y(&self) -> &[f64] {
        &self.dense.y1
    }

    fn interpolate(&self, t: f64, out: &mut [f64]) {
        self.dense.eval(t, out);
    }

    fn stats(&self) -> Stats {
        self.stats
    }
}
