//! The scenario an identification leaves: the plant it found and the uncertainty it could
//! not remove, ready for [`Scenario::design`] and `certify`.

use super::ScenarioError;
use super::schema::{Scenario, SegmentSpec, UncertaintySpec};
use crate::identify::{Identification, Physical};
use crate::model::{Segment, SegmentParams, UncertaintyClass};

impl Scenario {
    /// `template` with `[plant]` (and `[[segment]]`) set to the physical estimates of
    /// `fit`, `[uncertainty]` set to the simultaneous box (the `damping`, `elastic` and
    /// `stiffness` intervals, each the hull over the segments; `inertia` and `length` are
    /// the known values) and the residual bound `η` (class `component-sum`, which covers the
    /// visited state range only), and no `[excitation]`: the experiment's test torque is not
    /// part of the loop to design. The rest (target, controller, integrator, …) is the
    /// template's.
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
        scenario.uncertainty = Some(UncertaintySpec {
            class: Some(UncertaintyClass::ComponentSum),
            eta1: Some(fit.eta.eta1),
            eta2: Some(fit.eta.eta2),
            damping: Some(hull(|p| p.damping)),
            elastic: Some(hull(|p| p.elastic)),
            stiffness: Some(hull(|p| p.stiffness)),
            ..UncertaintySpec::default()
        });
        Ok(scenario)
    }
}
