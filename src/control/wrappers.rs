//! Controller wrappers: torque saturation and zero-order-hold sampling. Both pass the
//! wrapped law's continuous states through.

use crate::control::{Controller, LawDescription};
use crate::error::{Result, require_positive};
use crate::model::Arm;

/// The continuous-state methods of a wrapper: those of the wrapped law `$inner`, which
/// owns the states.
macro_rules! forward_states {
    ($self:ident => $inner:expr) => {
        fn state_dim(&$self) -> usize {
            $inner.state_dim()
        }
        fn initial_state(&$self, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
            $inner.initial_state(kappa, dkappa, state);
        }
        fn state_derivative(&$self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], dstate: &mut [f64]) {
            $inner.state_derivative(t, kappa, dkappa, state, dstate);
        }
    };
}

/// Clamps every torque component of the wrapped law to `[−limit, limit]`: each cable motor
/// saturates on its own.
#[derive(Debug, Clone, PartialEq)]
pub struct Saturated<C> {
    inner: C,
    limit: f64,
}

impl<C: Controller> Saturated<C> {
    /// Saturates `inner` at `±limit` per component.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `limit` is finite and > 0.
    pub fn new(inner: C, limit: f64) -> Result<Self> {
        Ok(Saturated { inner, limit: require_positive("limit", limit)? })
    }

    /// The torque limit.
    pub fn limit(&self) -> f64 {
        self.limit
    }

    /// The wrapped law.
    pub fn inner(&self) -> &C {
        &self.inner
    }
}

impl<C: Controller> Controller for Saturated<C> {
    fn torque(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], tau: &mut [f64]) {
        self.inner.torque(t, kappa, dkappa, state, tau);
        for t in tau {
            *t = t.clamp(-self.limit, self.limit);
        }
    }
    forward_states!(self => self.inner);
    fn sample_period(&self) -> Option<f64> {
        self.inner.sample_period()
    }
    fn sample(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
        self.inner.sample(t, kappa, dkappa, state);
    }
    fn switch_period(&self) -> Option<f64> {
        self.inner.switch_period()
    }
    fn switch(&mut self, t: f64) {
        self.inner.switch(t);
    }
    fn check(&self, arm: &Arm) -> Result<()> {
        self.inner.check(arm)
    }
    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Saturated { inner: Box::new(self.inner.describe()), limit: self.limit }
    }
}

/// Runs the wrapped continuous law as a discrete-time one: evaluated every `period`
/// seconds and held in between (zero-order hold), as a digital controller does. The
/// wrapped law's continuous states, if any, still evolve continuously; only its torque is
/// sampled.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampled<C> {
    inner: C,
    period: f64,
    /// The torque held since the last sample; empty before the first one.
    held: Vec<f64>,
}

impl<C: Controller> Sampled<C> {
    /// Samples `inner` every `period` seconds.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `period` is finite and > 0.
    pub fn new(inner: C, period: f64) -> Result<Self> {
        Ok(Sampled { inner, period: require_positive("period", period)?, held: Vec::new() })
    }

    /// The wrapped law.
    pub fn inner(&self) -> &C {
        &self.inner
    }
}

impl<C: Controller> Controller for Sampled<C> {
    /// The torque held since the last [`Controller::sample`] (zero before the first).
    fn torque(&self, _t: f64, _kappa: &[f64], _dkappa: &[f64], _state: &[f64], tau: &mut [f64]) {
        if self.held.len() == tau.len() {
            tau.copy_from_slice(&self.held);
        } else {
            tau.fill(0.0);
        }
    }
    forward_states!(self => self.inner);
    fn sample_period(&self) -> Option<f64> {
        Some(self.period)
    }
    fn sample(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
        self.inner.sample(t, kappa, dkappa, state);
        self.held.resize(kappa.len(), 0.0);
        self.inner.torque(t, kappa, dkappa, state, &mut self.held);
    }
    fn check(&self, arm: &Arm) -> Result<()> {
        self.inner.check(arm)
    }
    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Sampled { inner: Box::new(self.inner.describe()), period: self.period }
    }
}

impl<C: Controller + ?Sized> Controller for Box<C> {
    fn torque(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], tau: &mut [f64]) {
        (**self).torque(t, kappa, dkappa, state, tau);
    }
    forward_states!(self => (**self));
    fn sample_period(&self) -> Option<f64> {
        (**self).sample_period()
    }
    fn sample(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], state: &mut [f64]) {
        (**self).sample(t, kappa, dkappa, state);
    }
    fn switch_period(&self) -> Option<f64> {
        (**self).switch_period()
    }
    fn switch(&mut self, t: f64) {
        (**self).switch(t);
    }
    fn check(&self, arm: &Arm) -> Result<()> {
        (**self).check(arm)
    }
    fn linear_law(&self) -> Option<crate::control::LinearLaw<'_>> {
        (**self).linear_law()
    }
    fn describe(&self) -> LawDescription<'_> {
        (**self).describe()
    }
}
