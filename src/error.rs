//! The core error types: [`Error`] and the integrators' [`IntegrationError`]. This module
//! is a leaf: it imports nothing of the crate, so every other module can use it.
//!
//! - [`Error`]: every fallible function of the model, control, integration, simulation and
//!   stability modules returns [`Result<T>`](crate::Result), i.e. [`Error`]. Input errors
//!   name the offending field and its value.
//! - [`IntegrationError`] (time and [`FailureKind`]): why an
//!   [`Integrator`](crate::integrate::Integrator) stopped part-way. A run that fails
//!   part-way is *not* an `Err` of [`Simulation::run`](crate::Simulation::run): it returns a
//!   [`Run`](crate::Run) whose [`Outcome::Diverged`](crate::Outcome::Diverged) carries the
//!   `IntegrationError` next to the samples recorded before it, so nothing computed is lost
//!   and the error type need not know what a trajectory is.
//!   [`Run::completed`](crate::Run::completed) turns a run that did not complete into
//!   [`Error::Diverged`] or [`Error::Interrupted`] for callers that only want a full run.
//!
//! Scenario files have their own errors, which name the file's keys rather than Rust
//! fields: `ScenarioError` (a bad value, or a bad set-up found when the run starts) and,
//! with the `scenario-files` feature, `ParseError` (unreadable TOML or JSON), both in
//! [`scenario`](crate::scenario).

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong in the core library (see the [module docs](self) for the other types).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A scalar input is outside its admissible range (non-finite, negative, zero, …).
    #[error("invalid `{field}` = {value}: {reason}")]
    InvalidParameter {
        /// Name of the field, with the segment index where it applies (`segment[1].length`, 0-based, the name the scenario file uses for a per-segment override).
        field: String,
        /// The rejected value.
        value: f64,
        /// What the value must satisfy.
        reason: String,
    },
    /// A vector input has the wrong number of entries for the arm it is used with.
    #[error("`{field}` has {found} entries, expected {expected}")]
    DimensionMismatch {
        /// Name of the field.
        field: String,
        /// Length the arm requires.
        expected: usize,
        /// Length that was supplied.
        found: usize,
    },
    /// An arm must have at least one segment (`N ≥ 1`).
    #[error("an arm needs at least one segment, got N = 0")]
    NoSegments,
    /// The operation is not available for this input (e.g. feedforward on an arm whose
    /// segments cannot be actuated, `c* = 0`).
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// A nonlinear solve (static equilibrium, Newton iteration) did not converge.
    #[error("no convergence: {0}")]
    NoConvergence(String),
    /// A run did not reach its end: the integrator failed part-way. Only
    /// [`Run::completed`](crate::Run::completed) returns it; the samples recorded before
    /// the failure stay in the [`Run`](crate::Run).
    #[error("integration failed {0}")]
    Diverged(#[from] IntegrationError),
    /// A run did not reach its end: an observer stopped it at time `t`. Only
    /// [`Run::completed`](crate::Run::completed) returns it.
    #[error("the run was interrupted at t = {t}")]
    Interrupted {
        /// The time reached.
        t: f64,
    },
}

/// Why an integrator stopped before reaching the end of its span.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("at t = {t}: {kind}")]
pub struct IntegrationError {
    /// Time reached when the failure was detected (the start of the failing step).
    pub t: f64,
    /// The kind of failure.
    pub kind: FailureKind,
}

/// The ways a run can fail; see [`IntegrationError`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, thiserror::Error)]
#[non_exhaustive]
pub enum FailureKind {
    /// The state or its derivative became NaN or infinite.
    #[error("the state became non-finite")]
    NonFiniteState,
    /// The adaptive step size fell below the resolution of the time axis.
    #[error("step size {h:e} underflowed")]
    StepSizeUnderflow {
        /// The step size that was rejected.
        h: f64,
    },
    /// The run used up its step budget.
    #[error("step limit of {max_steps} steps reached")]
    StepLimit {
        /// The budget (see the integrator's configuration).
        max_steps: u64,
    },
    /// Newton's method failed in an implicit step that could not be retried with a smaller
    /// step (fixed-step mode).
    #[error("Newton's method did not converge")]
    NewtonFailure,
    /// `ode_solvers` reported stiffness. The adapter disables that test, so this is only
    /// seen if a future version ignores the setting.
    #[error("the ode_solvers stiffness test stopped the run")]
    StiffnessDetected,
    /// The system lacks the structure this integrator needs.
    #[error("the system is not of the second-order form this integrator requires")]
    StructureMismatch,
    /// An exponential integrator was given a system without a known linear part
    /// ([`OdeSystem::linear_part`](crate::integrate::OdeSystem::linear_part) is `None`).
    #[error("the exponential integrator needs a system with a known linear part, and this one has none")]
    NoLinearPart,
}

impl Error {
    /// Shorthand for [`Error::InvalidParameter`].
    pub(crate) fn invalid(field: impl Into<String>, value: f64, reason: impl Into<String>) -> Self {
        Error::InvalidParameter { field: field.into(), value, reason: reason.into() }
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn require_positive(field: &str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::invalid(field, value, "must be finite and > 0"))
    }
}

/// Checks that `value` is finite and non-negative.
pub(crate) fn require_non_negative(field: &str, value: f64) -> Result<f64> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(Error::invalid(field, value, "must be finite and >= 0"))
    }
}

/// Checks that `value` is finite.
pub(crate) fn require_finite(field: &str, value: f64) -> Result<f64> {
    if value.is_finite() { Ok(value) } else { Err(Error::invalid(field, value, "must be finite")) }
}
