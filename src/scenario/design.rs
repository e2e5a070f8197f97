//! Gain design for a scenario: [`design_gains`] with the scenario's loop, h-model,
//! uncertainty and parameter box, the gains substituted into `[controller]`.

use super::{Scenario, ScenarioError};
use crate::stability::RobustCertificate;
use crate::stability::design::{Design, Refusal, design_gains};

impl Scenario {
    /// The same scenario with gains `k1`, `k2`.
    pub fn with_gains(&self, k1: f64, k2: f64) -> Scenario {
        let mut s = self.clone();
        s.controller.k1 = k1.into();
        s.controller.k2 = k2.into();
        s
    }

    /// The robust certificate of the scenario's loop over its parameter box (a single
    /// cell, the point certificate's, when it has no intervals).
    ///
    /// # Errors
    /// [`ScenarioError`] for an invalid scenario, or naming `controller` when the
    /// certifier fails.
    pub fn robust_certificate(&self) -> Result<RobustCertificate, ScenarioError> {
        self.robust_certificate_at_least(0.0)
    }

    /// [`Scenario::robust_certificate`], stopping at the first plant whose own rate is below
    /// `required` ([`RobustCertifier::required_rate`](crate::stability::RobustCertifier::required_rate)).
    ///
    /// # Errors
    /// As [`Scenario::robust_certificate`].
    pub fn robust_certificate_at_least(&self, required: f64) -> Result<RobustCertificate, ScenarioError> {
        let prepared = self.prepare()?;
        let fail = |e: crate::Error| ScenarioError { key: "controller".into(), message: e.to_string() };
        prepared.robust_certifier().and_then(|c| c.required_rate(required).certify()).map_err(fail)
    }

    /// Gains that certify a V-rate of at least `rate` over the parameter box, with
    /// `k1 ≤ k1_max`, `k2 ≤ k2_max` (see [`design_gains`]); `Ok(Err(refusal))` with the
    /// largest certifiable rate when none do.
    ///
    /// # Errors
    /// [`ScenarioError`] naming the key for an invalid scenario or limit.
    pub fn design(&self, rate: f64, k1_max: f64, k2_max: f64) -> Result<Result<Design, Refusal>, ScenarioError> {
        let prepared = self.prepare()?;
        // A loop no gains can be certified for is refused with its reason, not with a
        // "largest certifiable rate" of 0.
        if let Some(reason) = prepared.robust_certifier().ok().and_then(|c| c.refusal_for_any_gains()) {
            return Err(ScenarioError {
                key: "controller".into(),
                message: format!("no gains can be designed: {reason}"),
            });
        }
        let certify = |k1: f64, k2: f64, required: f64| {
            let designed = self.with_gains(k1, k2);
            designed.robust_certificate_at_least(required).map_err(|e| crate::Error::Unsupported(e.to_string()))
        };
        let fail = |e: crate::Error| match e {
            crate::Error::InvalidParameter { field, value, reason } => {
                ScenarioError { key: field, message: format!("{reason} (got {value})") }
            }
            other => ScenarioError { key: "controller".into(), message: other.to_string() },
        };
        let bound = |k1: f64, k2: f64| {
            let designed = self.with_gains(k1, k2).prepare().map_err(|e| crate::Error::Unsupported(e.to_string()))?;
            designed.robust_certifier()?.rate_bound()
        };
        let mut found = design_gains(rate, k1_max, k2_max, certify, bound).map_err(fail)?;
        if let Ok(d) = &mut found {
            let designed = self.with_gains(d.k1, d.k2).prepare()?;
            d.rules = Some(designed.robust_certifier().and_then(|c| c.tuning_rules(rate, k2_max)).map_err(fail)?);
        }
        Ok(found)
    }
}
