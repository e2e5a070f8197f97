//! Gain design for a scenario: [`design_gains`] (a uniform arm) or [`design_segment_gains`]
//! (one pair per class of equal segments) with the scenario's loop, h-model, uncertainty
//! and parameter box, the gains substituted into `[controller]`.

use super::{GainSpec, Scenario, ScenarioError};
use crate::control::Gains;
use crate::stability::RobustCertificate;
use crate::stability::design::{Design, DesignOptions, GainPattern, Refusal, design_gains, design_segment_gains};

impl Scenario {
    /// The same scenario with gains `k1`, `k2`.
    pub fn with_gains(&self, k1: f64, k2: f64) -> Scenario {
        let mut s = self.clone();
        s.controller.k1 = k1.into();
        s.controller.k2 = k2.into();
        s
    }

    /// The same scenario with `gains`: `k1` and `k2` each one number when it is the same on
    /// every component, one `[θ, q]` row per segment otherwise.
    pub fn with_gain_rows(&self, gains: &Gains) -> Scenario {
        let mut s = self.clone();
        s.controller.k1 = GainSpec::from_rows(&gains.k1_rows());
        s.controller.k2 = GainSpec::from_rows(&gains.k2_rows());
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

    /// Gains that certify a V-rate of at least `options.rate` over the parameter box, within
    /// the limits: one `(k1, k2)` for every component when every segment is equal in the box
    /// ([`design_gains`]), otherwise (or when `options.per_component`) one per class of equal
    /// segments, minimising the largest `k1` ([`design_segment_gains`]). `Ok(Err(refusal))`
    /// with the largest certifiable rate when none do.
    ///
    /// # Errors
    /// [`ScenarioError`] naming the key for an invalid scenario or limit.
    pub fn design(&self, options: &DesignOptions) -> Result<Result<Design, Refusal>, ScenarioError> {
        let DesignOptions { rate, k1_max, k2_max, per_component } = *options;
        let prepared = self.prepare()?;
        // A loop no gains can be certified for is refused with its reason, not with a
        // "largest certifiable rate" of 0.
        if let Ok(certifier) = prepared.robust_certifier() {
            let refusal = (certifier.h_outside_bound().map(|r| ("uncertainty", r)))
                .or_else(|| certifier.refusal_for_any_gains().map(|r| ("controller", r)));
            if let Some((key, reason)) = refusal {
                return Err(ScenarioError { key: key.into(), message: format!("no gains can be designed: {reason}") });
            }
        }
        let fail = |e: crate::Error| match e {
            crate::Error::InvalidParameter { field, value, reason } => {
                ScenarioError { key: field, message: format!("{reason} (got {value})") }
            }
            other => ScenarioError { key: "controller".into(), message: other.to_string() },
        };
        let unsupported = |e: ScenarioError| crate::Error::Unsupported(e.to_string());
        let plants = prepared.parameter_box.unwrap_or_default();
        let boxes: Vec<_> = prepared.arm.segments().iter().map(|s| plants.segment_box(s.params())).collect();
        let class: Vec<usize> = {
            let mut firsts: Vec<usize> = Vec::new();
            (0..boxes.len())
                .map(|i| match firsts.iter().position(|&j| boxes[j] == boxes[i]) {
                    Some(c) => c,
                    None => {
                        firsts.push(i);
                        firsts.len() - 1
                    }
                })
                .collect()
        };
        let pattern = GainPattern::new(class).map_err(fail)?;
        let mut found = if pattern.classes() == 1 && !per_component {
            let certify = |k1: f64, k2: f64, required: f64| {
                self.with_gains(k1, k2).robust_certificate_at_least(required).map_err(unsupported)
            };
            let bound = |k1: f64, k2: f64| {
                let designed = self.with_gains(k1, k2).prepare().map_err(unsupported)?;
                designed.robust_certifier()?.rate_bound()
            };
            design_gains(rate, k1_max, k2_max, boxes.len(), certify, bound).map_err(fail)?
        } else {
            let certify = |gains: &Gains, required: f64| {
                self.with_gain_rows(gains).robust_certificate_at_least(required).map_err(unsupported)
            };
            let bounds = |gains: &Gains| {
                let designed = self.with_gain_rows(gains).prepare().map_err(unsupported)?;
                designed.robust_certifier()?.segment_rate_bounds()
            };
            design_segment_gains(rate, k1_max, k2_max, &pattern, certify, bounds).map_err(fail)?
        };
        if let Err(refusal) = &mut found {
            // Nothing certified at all: say why at the best gains, not only "rate 0".
            if refusal.best_rate == 0.0 {
                refusal.why = self.with_gain_rows(&refusal.best_gains).robust_certificate_at_least(rate)?.reason;
            }
        }
        if let Ok(d) = &mut found {
            // The tuning rules are for one (k1, k2).
            if d.gains.as_uniform().is_some() {
                let designed = self.with_gain_rows(&d.gains).prepare()?;
                d.rules = Some(designed.robust_certifier().and_then(|c| c.tuning_rules(rate, k2_max)).map_err(fail)?);
            }
        }
        Ok(found)
    }
}
