//! An L-stable, singly diagonally implicit Runge–Kutta method for stiff arms.

use crate::error::{IntegrationError, Result, require_positive};
use crate::integrate::linear::DenseLu;
use crate::integrate::stepper::{Mode, Stages, StepState, Stepper, forward_to_stepper};
use crate::integrate::tableau::SdirkTableau;
use crate::integrate::{Integrator, OdeSystem, StepControl, Tolerance};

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
    core: Stepper,
    newton: NewtonStages,
}

/// The stages of an SDIRK tableau, each solved by simplified Newton.
#[derive(Debug, Clone)]
struct NewtonStages {
    tableau: SdirkTableau,
    newton_tol: f64,
    max_newton: u32,
    jac: Vec<f64>,
    jac_fresh: bool,
    lu: Option<DenseLu>,
    k: Vec<Vec<f64>>,
    base: Vec<f64>,
    z: Vec<f64>,
    r: Vec<f64>,
    err: Vec<f64>,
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
        let fixed = matches!(mode, Mode::Fixed { .. });
        Sdirk4 {
            core: Stepper::new(mode),
            newton: NewtonStages {
                tableau: SdirkTableau::SDIRK4,
                newton_tol: if fixed { 1e-12 } else { 0.03 },
                max_newton: if fixed { 20 } else { 7 },
                jac: Vec::new(),
                jac_fresh: false,
                lu: None,
                k: Vec::new(),
                base: Vec::new(),
                z: Vec::new(),
                r: Vec::new(),
                err: Vec::new(),
            },
        }
    }
}

impl NewtonStages {
    /// Size of a Newton correction: the scaled RMS norm under the step's `tolerance`
    /// (converged below `0.03`, a fraction of the step's error budget), a relative max-norm
    /// for fixed steps.
    fn correction_norm(&self, dz: &[f64], tolerance: Option<&Tolerance>) -> f64 {
        match tolerance {
            Some(tol) => tol.error_norm(dz, &self.z, &self.z),
            None => dz.iter().zip(&self.z).map(|(d, z)| d.abs() / (1.0 + z.abs())).fold(0.0, f64::max),
        }
    }

    /// Forward-difference Jacobian at the current point, column-major in `self.jac`.
    fn evaluate_jacobian(&mut self, sys: &mut dyn OdeSystem, state: &mut StepState) {
        let d = &state.dense;
        let n = d.y1.len();
        let t = d.t1;
        self.z.copy_from_slice(&d.y1);
        for j in 0..n {
            let saved = self.z[j];
            let delta = f64::EPSILON.sqrt() * saved.abs().max(1e-3);
            self.z[j] = saved + delta;
            sys.rhs(t, &self.z, &mut self.r);
            self.z[j] = saved;
            let col = &mut self.jac[j * n..(j + 1) * n];
            for i in 0..n {
                col[i] = (self.r[i] - d.f1[i]) / delta;
            }
        }
        state.stats.rhs_evals += n as u64;
        state.stats.jacobian_evals += 1;
        self.jac_fresh = true;
    }
}

impl Stages for NewtonStages {
    fn error_order(&self) -> u32 {
        self.tableau.error_order
    }

    fn prepare(&mut self, _sys: &mut dyn OdeSystem, _t0: f64, n: usize) -> Result<(), IntegrationError> {
        self.k.resize_with(self.tableau.stages(), Vec::new);
        for v in self.k.iter_mut().chain([&mut self.base, &mut self.z, &mut self.r, &mut self.err]) {
            v.resize(n, 0.0);
        }
        self.jac.resize(n * n, 0.0);
        if self.lu.as_ref().is_none_or(|lu| lu.dim() != n) {
            self.lu = Some(DenseLu::new(n));
        }
        self.jac_fresh = false;
        Ok(())
    }

    fn begin_step(&mut self, sys: &mut dyn OdeSystem, state: &mut StepState) {
        if !self.jac_fresh {
            self.evaluate_jacobian(sys, state);
        }
    }

    /// One attempt of size `h`; `None` when Newton failed to converge (or the matrix is
    /// singular).
    fn attempt(
        &mut self,
        sys: &mut dyn OdeSystem,
        state: &mut StepState,
        h: f64,
        tolerance: Option<&Tolerance>,
    ) -> Option<f64> {
        let SdirkTableau { gamma, c, a, b, b_hat, .. } = self.tableau;
        let (d, stats) = (&state.dense, &mut state.stats);
        let n = d.y1.len();
        let t = d.t1;
        let lu = self.lu.as_mut()?;
        {
            let mut m = lu.matrix_mut();
            for j in 0..n {
                for i in 0..n {
                    let id = if i == j { 1.0 } else { 0.0 };
                    m[(i, j)] = id - h * gamma * self.jac[j * n + i];
                }
            }
        }
        stats.lu_decompositions += 1;
        if !lu.factor() {
            return None;
        }
        for i in 0..self.tableau.stages() {
            for m in 0..n {
                let mut acc = 0.0;
                for j in 0..i {
                    acc += a[i][j] * self.k[j][m];
                }
                self.base[m] = d.y1[m] + h * acc;
            }
            // Start from the previous stage's slope (the step's initial slope for stage 0).
            let (prev, cur) = self.k.split_at_mut(i);
            cur[0].copy_from_slice(if i == 0 { &d.f1 } else { &prev[i - 1] });
            let mut converged = false;
            let mut last = f64::INFINITY;
            for iteration in 0..self.max_newton {
                for m in 0..n {
                    self.z[m] = self.base[m] + h * gamma * self.k[i][m];
                }
                sys.rhs(t + c[i] * h, &self.z, &mut self.r);
                stats.rhs_evals += 1;
                stats.newton_iterations += 1;
                for m in 0..n {
                    self.r[m] -= self.k[i][m];
                }
                self.lu.as_mut()?.solve(&mut self.r);
                for m in 0..n {
                    self.k[i][m] += self.r[m];
                    self.r[m] *= h * gamma;
                }
                let size = self.correction_norm(&self.r, tolerance);
                if !size.is_finite() {
                    return None;
                }
                // The distance to the stage's solution is about θ/(1 − θ) times the last
                // correction, θ the observed contraction rate (Hairer & Wanner IV.8): a
                // small correction alone is not convergence when θ is close to 1.
                let converged_now = if iteration == 0 {
                    size <= 1e-2 * self.newton_tol
                } else {
                    let theta = size / last;
                    if theta >= 1.0 {
                        return None;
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
                return None;
            }
        }
        for m in 0..n {
            let (mut acc, mut err) = (0.0, 0.0);
            for j in 0..self.tableau.stages() {
                acc += b[j] * self.k[j][m];
                err += (b[j] - b_hat[j]) * self.k[j][m];
            }
            state.y_new[m] = d.y1[m] + h * acc;
            self.err[m] = h * err;
        }
        let Some(tolerance) = tolerance else { return Some(0.0) };
        self.lu.as_mut()?.solve(&mut self.err);
        Some(tolerance.error_norm(&self.err, &d.y1, &state.y_new))
    }

    fn end_slope(&mut self, sys: &mut dyn OdeSystem, state: &mut StepState) {
        // The method is stiffly accurate (y_new is the last stage), so K_5 ≈ f(y_new), but
        // only to the Newton tolerance. The forward-difference Jacobian divides
        // f(y + δ) − f(y) by δ ≈ 1e-8·|y|: a base slope off by the Newton residual would
        // put residual/δ into every column (the cause of wrong solutions at loose
        // tolerances, error 1e0–1e4 on fig5-bench at rtol ≥ 1e-5). One exact evaluation.
        let d = &mut state.dense;
        sys.rhs(d.t1, &d.y1, &mut d.f1);
        state.stats.rhs_evals += 1;
        self.jac_fresh = false;
    }
}

impl Integrator for Sdirk4 {
    fn name(&self) -> &str {
        match self.core.mode {
            Mode::Fixed { .. } => "sdirk4-fixed",
            Mode::Adaptive(_) => "sdirk4",
        }
    }

    forward_to_stepper!(newton);

    fn interpolate(&self, t: f64, out: &mut [f64]) {
        self.core.state.dense.eval(t, out);
    }
}
