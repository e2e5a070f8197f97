//! Semi-implicit (symplectic) Euler for second-order systems.

use crate::error::{FailureKind, IntegrationError, Result, require_positive};
use crate::integrate::{HermiteStep, Integrator, OdeSystem, Stats, all_finite, step_size::fixed_step};

/// Semi-implicit Euler for `ẍ = a(t, x, ẋ)`: `v_{n+1} = v_n + h a(t_n, x_n, v_n)`,
/// `x_{n+1} = x_n + h v_{n+1}`. First order, one evaluation per step, and symplectic for
/// conservative mechanics, so the undamped arm's energy does not drift.
///
/// Needs a system with [`OdeSystem::second_order_split`] (the closed loop has it).
#[derive(Debug, Clone)]
pub struct SemiImplicitEuler {
    dt: f64,
    dense: HermiteStep,
    stats: Stats,
}

impl SemiImplicitEuler {
    /// Fixed step `dt`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `dt` is finite and > 0.
    pub fn new(dt: f64) -> Result<Self> {
        Ok(SemiImplicitEuler {
            dt: require_positive("dt", dt)?,
            dense: HermiteStep::default(),
            stats: Stats::default(),
        })
    }
}

impl Integrator for SemiImplicitEuler {
    fn name(&self) -> &str {
        "semi-implicit-euler"
    }

    fn init(&mut self, sys: &mut dyn OdeSystem, t0: f64, y0: &[f64]) -> Result<(), IntegrationError> {
        if sys.second_order_split().map(|n| 2 * n) != Some(y0.len()) {
            return Err(IntegrationError { t: t0, kind: FailureKind::StructureMismatch });
        }
        let mut f0 = vec![0.0; y0.len()];
        sys.rhs(t0, y0, &mut f0);
        self.stats.rhs_evals += 1;
        if !all_finite(y0) || !all_finite(&f0) {
            return Err(IntegrationError { t: t0, kind: FailureKind::NonFiniteState });
        }
        self.dense.reset(t0, y0, &f0);
        Ok(())
    }

    fn step(&mut self, sys: &mut dyn OdeSystem, t_stop: f64) -> Result<(), IntegrationError> {
        let t = self.dense.t1;
        let (h, t_new) = fixed_step(t, self.dt, t_stop)?;
        self.dense.advance();
        let n = self.dense.y0.len() / 2;
        let d = &mut self.dense;
        for i in 0..n {
            let v = d.y0[n + i] + h * d.f0[n + i];
            d.y1[n + i] = v;
            d.y1[i] = d.y0[i] + h * v;
        }
        d.t1 = t_new;
        sys.rhs(t_new, &d.y1, &mut d.f1);
        self.stats.rhs_evals += 1;
        if !all_finite(&d.y1) {
            return Err(IntegrationError { t, kind: FailureKind::NonFiniteState });
        }
        self.stats.accepted_steps += 1;
        Ok(())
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
