//! The `ode_solvers` crate's Dopri5 behind this crate's [`Integrator`] trait.

use std::cell::RefCell;

use nalgebra::DVector;
use ode_solvers::continuous_output_model::ContinuousOutputModel;
use ode_solvers::dop_shared::{IntegrationError as OdeError, OutputType};

use crate::error::{FailureKind, IntegrationError, Result};
use crate::integrate::{Integrator, OdeSystem, Stats, Tolerance, all_finite};

/// `ode_solvers::Dopri5` as an [`Integrator`], for comparison with the native
/// [`ExplicitRk::dopri5`](crate::integrate::ExplicitRk::dopri5).
///
/// One [`step`](Integrator::step) runs `ode_solvers` over the whole interval to `t_stop`;
/// dense output is the crate's own continuous output model (Dopri5's fourth-order
/// extension). The adapter works around the crate's known defects:
/// - its stiffness test (`n_stiff`) would abort long runs of the paper's closed loop, which
///   sits on the explicit stability edge; it is disabled;
/// - its fixed-grid dense output extrapolates the last sample at a grid-aligned end time;
///   the adapter evaluates the continuous output model instead, and takes the end state
///   from the last accepted step;
/// - its step budget defaults to 100 000; the adapter lifts it;
/// - its continuous output model records breakpoints by `|t|`, so intervals at negative
///   times are looked up wrongly; the adapter integrates in time shifted to start at 0
///   (`s = t − t_start`), which also makes a run end exactly on `t_stop` instead of one
///   ulp away after summing step sizes.
///
/// It uses `ode_solvers`' own PI step-size controller (β = 0.04), so its step sequence
/// differs from the native integrator's; at tight tolerances both agree to well below the
/// tolerance. Each step allocates (the crate's API returns owned vectors).
#[derive(Debug, Clone)]
pub struct OdeSolversDopri5 {
    tolerance: Tolerance,
    /// Time and state at the end of the last accepted step.
    t: f64,
    y: Vec<f64>,
    /// Dense output of the last `step`, in time shifted by `model_start`.
    model: ContinuousOutputModel<f64, DVector<f64>>,
    model_start: f64,
    stats: Stats,
}

impl OdeSolversDopri5 {
    /// Tolerances `rtol`, `atol`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for non-positive tolerances.
    pub fn new(rtol: f64, atol: f64) -> Result<Self> {
        Ok(OdeSolversDopri5 {
            tolerance: Tolerance::new(rtol, atol)?,
            t: f64::NAN,
            y: Vec::new(),
            model: ContinuousOutputModel::default(),
            model_start: 0.0,
            stats: Stats::default(),
        })
    }
}

/// The system as `ode_solvers` sees it, in shifted time `s = t − start ≥ 0`.
struct Bridge<'a> {
    sys: RefCell<&'a mut dyn OdeSystem>,
    start: f64,
    end: &'a mut (f64, Vec<f64>),
}

impl ode_solvers::System<f64, DVector<f64>> for Bridge<'_> {
    fn system(&self, s: f64, y: &DVector<f64>, dy: &mut DVector<f64>) {
        self.sys.borrow_mut().rhs(self.start + s, y.as_slice(), dy.as_mut_slice());
    }

    fn solout(&mut self, s: f64, y: &DVector<f64>, _dy: &DVector<f64>) -> bool {
        self.end.0 = self.start + s;
        self.end.1.copy_from_slice(y.as_slice());
        false
    }
}

impl Integrator for OdeSolversDopri5 {
    fn name(&self) -> &str {
        "adapter-dopri5"
    }

    fn init(&mut self, sys: &mut dyn OdeSystem, t0: f64, y0: &[f64]) -> Result<(), IntegrationError> {
        let mut f0 = vec![0.0; y0.len()];
        sys.rhs(t0, y0, &mut f0);
        self.stats.rhs_evals += 1;
        if !all_finite(y0) || !all_finite(&f0) {
            return Err(IntegrationError { t: t0, kind: FailureKind::NonFiniteState });
        }
        self.t = t0;
        self.y = y0.to_vec();
        Ok(())
    }

    fn step(&mut self, sys: &mut dyn OdeSystem, t_stop: f64) -> Result<(), IntegrationError> {
        let t = self.t;
        let mut end = (t, self.y.clone());
        let bridge = Bridge { sys: RefCell::new(sys), start: t, end: &mut end };
        let tol = self.tolerance;
        let span = t_stop - t;
        let mut solver = ode_solvers::Dopri5::from_param(
            bridge,
            0.0,
            span,
            0.0,
            DVector::from_column_slice(&self.y),
            tol.rtol(),
            tol.atol(),
            0.9,
            0.04,
            0.2,
            10.0,
            span,
            0.0,
            u32::MAX,
            u32::MAX,
            OutputType::Continuous,
        );
        let mut model = ContinuousOutputModel::default();
        let outcome = solver.integrate_with_continuous_output_model(&mut model);
        self.model = model;
        self.model_start = t;
        drop(solver);
        let reached = end.0;
        (self.t, self.y) = end;
        match outcome {
            Ok(s) => {
                // The solver ended on s = span; t + span may differ from t_stop in the
                // last bit, and a run must end exactly where it was asked to.
                self.t = t_stop;
                self.stats.rhs_evals += u64::from(s.num_eval);
                self.stats.accepted_steps += u64::from(s.accepted_steps);
                self.stats.rejected_steps += u64::from(s.rejected_steps);
            }
            Err(e) => {
                let kind = match e {
                    OdeError::MaxNumStepReached { n_step, .. } => FailureKind::StepLimit { max_steps: n_step.into() },
                    OdeError::StepSizeUnderflow { .. } => FailureKind::StepSizeUnderflow { h: 0.0 },
                    OdeError::StiffnessDetected { .. } => FailureKind::StiffnessDetected,
                };
                return Err(IntegrationError { t: reached, kind });
            }
        }
        if !all_finite(self.y()) {
            return Err(IntegrationError { t: reached, kind: FailureKind::NonFiniteState });
        }
        Ok(())
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn y(&self) -> &[f64] {
        &self.y
    }

    fn interpolate(&self, t: f64, out: &mut [f64]) {
        match self.model.evaluate(t - self.model_start) {
            Some(y) if t < self.t() => out.copy_from_slice(y.as_slice()),
            _ => out.copy_from_slice(self.y()),
        }
    }

    fn stats(&self) -> Stats {
        self.stats
    }
}
