//! Semi-implicit (symplectic) Euler for second-order systems.

use crate::error::{FailureKind, IntegrationError, Result, require_positive};
use crate::integrate::stepper::{Mode, Stages, StepState, Stepper, forward_to_stepper};
use crate::integrate::{Integrator, OdeSystem, Tolerance};

/// Semi-implicit Euler for `ẍ = a(t, x, ẋ)`: `v_{n+1} = v_n + h a(t_n, x_n, v_n)`,
/// `x_{n+1} = x_n + h v_{n+1}`. First order, one evaluation per step, and symplectic for
/// conservative mechanics, so the undamped arm's energy does not drift.
///
/// Needs a system with [`OdeSystem::second_order_split`] (the closed loop has it).
#[derive(Debug, Clone)]
pub struct SemiImplicitEuler {
    core: Stepper,
    stage: EulerStage,
}

/// The one stage: the acceleration at the step's start.
#[derive(Debug, Clone)]
struct EulerStage;

impl SemiImplicitEuler {
    /// Fixed step `dt`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `dt` is finite and > 0.
    pub fn new(dt: f64) -> Result<Self> {
        Ok(SemiImplicitEuler { core: Stepper::new(Mode::Fixed { dt: require_positive("dt", dt)? }), stage: EulerStage })
    }
}

impl Stages for EulerStage {
    fn error_order(&self) -> u32 {
        1
    }

    fn prepare(&mut self, sys: &mut dyn OdeSystem, t0: f64, n: usize) -> Result<(), IntegrationError> {
        if sys.second_order_split().map(|m| 2 * m) != Some(n) {
            return Err(IntegrationError { t: t0, kind: FailureKind::StructureMismatch });
        }
        Ok(())
    }

    fn attempt(&mut self, _: &mut dyn OdeSystem, state: &mut StepState, h: f64, _: Option<&Tolerance>) -> Option<f64> {
        let d = &state.dense;
        let n = d.y1.len() / 2;
        for i in 0..n {
            let v = d.y1[n + i] + h * d.f1[n + i];
            state.y_new[n + i] = v;
            state.y_new[i] = d.y1[i] + h * v;
        }
        Some(0.0)
    }

    fn end_slope(&mut self, sys: &mut dyn OdeSystem, state: &mut StepState) {
        let d = &mut state.dense;
        sys.rhs(d.t1, &d.y1, &mut d.f1);
        state.stats.rhs_evals += 1;
    }
}

impl Integrator for SemiImplicitEuler {
    fn name(&self) -> &str {
        "semi-implicit-euler"
    }

    forward_to_stepper!(stage);

    fn interpolate(&self, t: f64, out: &mut [f64]) {
        self.core.state.dense.eval(t, out);
    }
}
