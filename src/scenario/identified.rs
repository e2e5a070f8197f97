//! The scenario an identification leaves: the plant it found and the uncertainty it could
//! not remove, ready for [`Scenario::design`] and `certify`.

use super::ScenarioError;
use super::schema::{HSpec, Scenario, SegmentSpec, UncertaintySpec};
use crate::identify::{Identification, Physical};
use crate::model::{Segment, SegmentParams, UncertaintyClass};

impl Scenario {
    /// `template` with `[plant]` (and `[[segment]]`) set to the physical estimates of
    /// `fit`, `[uncertainty]` set to the simultaneous box (the `damping`, `elastic` and
    /// `stiffness` intervals, each the hull over the segments; `inertia` and `length` are
    /// the known values) and the residual bound `η` (class `component-sum`, `eta1`, `eta2`,
    /// and `eta0` = the stacked norm over the components of `η0 + η1|κ_d − centre|`, the
    /// bound re-centred from the run's mean curvature on the template's target; it covers
    /// the visited state range only), no `[h]` (the identified model has no h-term: `η`
    /// bounds all the linear model leaves, so a template's h-model would count it twice) and
    /// no `[excitation]`: the experiment's test torque is not part of the loop to design.
    /// The rest (target, controller, integrator, …) is the template's.
    ///
    /// # Errors
    /// [`ScenarioError`] naming `segments` when the template's segment count differs from
    /// the fit's, `plant` when the fit has no physical parameters (identified without
    /// `I_p` and `l`), and `segment[i]` when the estimates are not a valid plant.
    pub fn identified(template: &Scenario, fit: &Identification) -> Result<Scenario, ScenarioError> {
        let n = fit.estimates.len();
        if template.segments != n {
            return Err(ScenarioError::new(
                "segments",
                format!("the template has {} segments, the identified run {n}", template.segments),
            ));
        }
        let mut params = Vec::with_capacity(n);
        for (i, e) in fit.estimates.iter().enumerate() {
            let p = e.physical.ok_or_else(|| {
                ScenarioError::new("plant", "the identification has no physical parameters: give I_p and l")
            })?;
            let segment = SegmentParams {
                inertia_density: p.inertia,
                damping: p.damping,
                elastic: p.elastic,
                stiffness: p.stiffness,
                length: p.length,
            };
            Segment::new(segment).map_err(|err| {
                ScenarioError::new(
                    format!("segment[{i}]"),
                    format!("the estimates are not a valid plant ({err}); record a longer or better-excited run"),
                )
            })?;
            params.push(segment);
        }
        let mut scenario = template.clone();
        scenario.excitation = None;
        scenario.plant = params[0];
        scenario.segment = params.iter().map(|p| SegmentSpec::between(params[0], *p)).collect();
        while scenario.segment.last().is_some_and(|s| *s == SegmentSpec::default()) {
            scenario.segment.pop();
        }
        let hull = |f: fn(&Physical<[f64; 2]>) -> [f64; 2]| -> [f64; 2] {
            let (lo, hi) = fit
                .bounds
                .iter()
                .filter_map(|b| b.physical.as_ref())
                .map(f)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| (lo.min(r[0]), hi.max(r[1])));
            [lo, hi]
        };
        // The fit's bound is about the run's mean curvature, the certificates' about the
        // target: per component `|κ − κ̄| ≤ |κ − κ_d| + |κ_d − κ̄|`, so the constant part at
        // the target is `η0 + η1|κ_d − κ̄|`, and `eta0` bounds its stacked norm.
        let eta = &fit.eta;
        let targets = scenario.target.kappa.iter().flat_map(|row| [row[0], row[1]]);
        let eta0 = targets
            .zip(&eta.centre)
            .map(|(target, centre)| (eta.eta0 + eta.eta1 * (target - centre).abs()).powi(2))
            .sum::<f64>()
            .sqrt();
        scenario.h = HSpec::None;
        scenario.uncertainty = Some(UncertaintySpec {
            class: Some(UncertaintyClass::ComponentSum),
            eta1: Some(eta.eta1),
            eta2: Some(eta.eta2),
            eta0: Some(eta0),
            damping: Some(hull(|p| p.damping)),
            elastic: Some(hull(|p| p.elastic)),
            stiffness: Some(hull(|p| p.stiffness)),
            ..UncertaintySpec::default()
        });
        Ok(scenario)
    }
}
