//! Error norms and step-size control shared by the adaptive integrators.

use serde::{Deserialize, Serialize};

use crate::error::{FailureKind, IntegrationError, Result, require_positive};
use crate::integrate::OdeSystem;

/// Relative and absolute tolerances of an adaptive integrator. A step is accepted when the
/// RMS over components of `err_i / (atol + rtol·max(|y_i|, |y_i,new|))` is at most 1, as
/// in Hairer's codes and scipy's `solve_ivp`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tolerance {
    rtol: f64,
    atol: f64,
}

impl Tolerance {
    /// The crate's default tolerances, `rtol = 1e-8`, `atol = 1e-10`: what a
    /// [`Simulation`](crate::Simulation) and a scenario use unless told otherwise (tight
    /// enough that the integration error stays below plotting and certificate resolution
    /// for the paper's scenarios).
    pub const DEFAULT: Tolerance = Tolerance { rtol: 1e-8, atol: 1e-10 };

    /// `rtol`, `atol`, both finite and > 0.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming `rtol` or `atol`.
    pub fn new(rtol: f64, atol: f64) -> Result<Self> {
        Ok(Tolerance { rtol: require_positive("rtol", rtol)?, atol: require_positive("atol", atol)? })
    }

    /// The relative tolerance.
    pub const fn rtol(&self) -> f64 {
        self.rtol
    }

    /// The absolute tolerance.
    pub const fn atol(&self) -> f64 {
        self.atol
    }

    /// The scaled RMS norm of `err` for a step from `y0` to `y1`.
    pub(crate) fn error_norm(&self, err: &[f64], y0: &[f64], y1: &[f64]) -> f64 {
        let mut sum = 0.0;
        for i in 0..err.len() {
            let scale = self.atol + self.rtol * y0[i].abs().max(y1[i].abs());
            sum += (err[i] / scale).powi(2);
        }
        (sum / err.len().max(1) as f64).sqrt()
    }
}

impl Default for Tolerance {
    /// [`Tolerance::DEFAULT`].
    fn default() -> Self {
        Tolerance::DEFAULT
    }
}

/// Step-size control of an adaptive integrator: tolerances plus the classic safeguards.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepControl {
    /// The tolerances.
    pub tolerance: Tolerance,
    /// Safety factor on the optimal step, `0.9`.
    pub safety: f64,
    /// Smallest step-size ratio between consecutive attempts, `0.2`.
    pub min_factor: f64,
    /// Largest step-size ratio between consecutive attempts, `10`.
    pub max_factor: f64,
    /// Largest step size, `∞`.
    pub max_step: f64,
    /// First step size; `None` selects it automatically (Hairer's algorithm, one extra
    /// right-hand-side evaluation).
    pub first_step: Option<f64>,
    /// Budget of attempted steps before the run fails with
    /// [`FailureKind::StepLimit`], `10^8`.
    pub max_steps: u64,
}

impl StepControl {
    /// Default safeguards around `tolerance` (scipy's values).
    pub fn new(tolerance: Tolerance) -> Self {
        StepControl {
            tolerance,
            safety: 0.9,
            min_factor: 0.2,
            max_factor: 10.0,
            max_step: f64::INFINITY,
            first_step: None,
            max_steps: 100_000_000,
        }
    }

    /// Checks the safeguards (the tolerance is valid by construction).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, v: f64, why: &str| Err(crate::Error::invalid(f, v, why));
        if !(self.safety > 0.0 && self.safety <= 1.0) {
            return bad("safety", self.safety, "must be in (0, 1]");
        }
        if !(self.min_factor > 0.0 && self.min_factor < 1.0) {
            return bad("min_factor", self.min_factor, "must be in (0, 1)");
        }
        if !(self.max_factor > 1.0 && self.max_factor.is_finite()) {
            return bad("max_factor", self.max_factor, "must be finite and > 1");
        }
        if self.max_step.is_nan() || self.max_step <= 0.0 {
            return bad("max_step", self.max_step, "must be > 0");
        }
        if let Some(h) = self.first_step {
            require_positive("first_step", h)?;
        }
        Ok(())
    }

    /// The factor to multiply `h` by after a step with scaled error `err` from a method
    /// whose error estimate has order `q` (exponent `1/(q+1)`). `after_reject` forbids
    /// growth right after a rejection.
    pub(crate) fn factor(&self, err: f64, q: u32, after_reject: bool) -> f64 {
        let raw = if err == 0.0 { self.max_factor } else { self.safety * err.powf(-1.0 / (q as f64 + 1.0)) };
        if err <= 1.0 {
            let f = raw.min(self.max_factor);
            if after_reject { f.min(1.0) } else { f }
        } else {
            raw.clamp(self.min_factor, 1.0)
        }
    }

    /// Hairer's initial step (as scipy's `select_initial_step`), for a method whose error
    /// estimate has order `q`. `f0 = f(t0, y0)`; `y1`, `f1` are scratch. One evaluation.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn initial_step(
        &self,
        sys: &mut dyn OdeSystem,
        t0: f64,
        y0: &[f64],
        f0: &[f64],
        q: u32,
        span: f64,
        y1: &mut [f64],
        f1: &mut [f64],
    ) -> f64 {
        if let Some(h) = self.first_step {
            return h.min(span).min(self.max_step);
        }
        let tol = &self.tolerance;
        let n = y0.len().max(1) as f64;
        let rms = |v: &mut dyn Iterator<Item = f64>| (v.map(|x| x * x).sum::<f64>() / n).sqrt();
        let scale = |i: usize| tol.atol + tol.rtol * y0[i].abs();
        let d0 = rms(&mut (0..y0.len()).map(|i| y0[i] / scale(i)));
        let d1 = rms(&mut (0..y0.len()).map(|i| f0[i] / scale(i)));
        let h0 = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
        let h0 = h0.min(span);
        for i in 0..y0.len() {
            y1[i] = y0[i] + h0 * f0[i];
        }
        sys.rhs(t0 + h0, y1, f1);
        let d2 = rms(&mut (0..y0.len()).map(|i| (f1[i] - f0[i]) / scale(i))) / h0;
        let h1 = if d1 <= 1e-15 && d2 <= 1e-15 {
            (h0 * 1e-3).max(1e-6)
        } else {
            (0.01 / d1.max(d2)).powf(1.0 / (q as f64 + 1.0))
        };
        let h = (100.0 * h0).min(h1).min(span).min(self.max_step);
        if h.is_finite() && h > 0.0 { h } else { h0 }
    }
}

/// The step `h` to take from `t` with nominal size `dt`, ending at `t_new`: `t_stop` is hit
/// exactly when the nominal step reaches it (or falls short of it by a sliver of `10⁻⁹ dt`).
/// `h` is `t_new − t` as represented, not `dt`: far from `t = 0` the sum `t + dt` rounds,
/// and a state advanced by `dt` would drift from the time it is reported at.
///
/// # Errors
/// [`FailureKind::StepSizeUnderflow`] when `dt` is too small to move `t` at all (below half
/// an ulp of `t`): the run would otherwise loop for ever.
pub(crate) fn fixed_step(t: f64, dt: f64, t_stop: f64) -> Result<(f64, f64), IntegrationError> {
    let t_new = if t + dt >= t_stop - 1e-9 * dt { t_stop } else { t + dt };
    let h = t_new - t;
    if h > 0.0 { Ok((h, t_new)) } else { Err(IntegrationError { t, kind: FailureKind::StepSizeUnderflow { h: dt } }) }
}

/// What an adaptive integrator carries from one attempt to the next: the step size to try,
/// whether the last attempt was rejected (no growth right after a rejection), and the
/// attempts spent against [`StepControl::max_steps`]. Shared by every adaptive method so
/// that they all follow the same acceptance rules.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct StepSizer {
    /// The step size the next attempt will try (0 until the first step is chosen).
    pub h: f64,
    after_reject: bool,
    /// The last attempt was shortened to end on `t_stop`.
    clipped: bool,
    attempts: u64,
}

impl StepSizer {
    /// Forgets a rejection at a restart. The step size and the attempt budget carry over:
    /// a sampled controller restarts the integrator at every sample of one run.
    pub fn restart(&mut self) {
        self.after_reject = false;
    }

    /// Whether a first step still has to be chosen.
    pub fn needs_initial_step(&self) -> bool {
        self.h.is_nan() || self.h <= 0.0
    }

    /// The next attempt from `t` toward `t_stop`: its size and end time, or the failure
    /// that ends the run (attempt budget spent, or a step size below round-off at `t`).
    pub fn propose(&mut self, control: &StepControl, t: f64, t_stop: f64) -> Result<(f64, f64), IntegrationError> {
        self.attempts += 1;
        if self.attempts > control.max_steps {
            return Err(IntegrationError { t, kind: FailureKind::StepLimit { max_steps: control.max_steps } });
        }
        let nominal = self.h.min(control.max_step);
        let (h, t_new) = fixed_step(t, nominal, t_stop)?;
        // Not `h < self.h`: h is t_new − t as represented, a rounding below nominal
        // anywhere, and mistaking that for a cut would stop the step from ever shrinking
        // (fig5-bench went from 1 to 26 rejections that way).
        self.clipped = t_new == t_stop && h < nominal;
        if h <= 10.0 * f64::EPSILON * t.abs().max(1e-300) {
            return Err(IntegrationError { t, kind: FailureKind::StepSizeUnderflow { h } });
        }
        Ok((h, t_new))
    }

    /// After an accepted attempt of size `h` with scaled error `norm ≤ 1` from an estimate
    /// of order `q`.
    pub fn accepted(&mut self, control: &StepControl, h: f64, norm: f64, q: u32) {
        let factor = control.factor(norm, q, self.after_reject);
        self.after_reject = false;
        // A step cut short by t_stop says nothing about the step size to try next.
        self.h = if self.clipped { self.h.max(h * factor) } else { h * factor };
    }

    /// After a rejected attempt of size `h` with scaled error `norm > 1`; a non-finite
    /// norm (the attempt overflowed) cuts the step tenfold.
    pub fn rejected(&mut self, control: &StepControl, h: f64, norm: f64, q: u32) {
        self.after_reject = true;
        self.h = h * if norm.is_finite() { control.factor(norm, q, false) } else { 0.1 };
    }

    /// After an attempt that failed before its error was known (an implicit method's
    /// Newton iteration did not converge): halve the step.
    pub fn failed(&mut self, h: f64) {
        self.after_reject = true;
        self.h = 0.5 * h;
    }
}
