//! Gain design: the smallest `k1` (within 2 %) and, at it, the `k2` of largest rate, such
//! that the robust certificate ([`RobustCertifier`](super::RobustCertifier)) of the loop as
//! configured certifies a V-rate of at least `R` over the parameter box.
//!
//! # The search
//!
//! `f(k1) = max_{0 ≤ k2 ≤ k2_max} rate(k1, k2)`, with `rate` the certified robust rate (0
//! when not certified). The smallest `k1` gives the smallest peak torque `k1·|e(0)|` for a
//! step command. `k2` is maximised on a grid of [`K2_GRID`] points, refined by golden
//! section around the best (while bisecting, a quick pass first asks each grid point only
//! whether it reaches `R`). `f` is taken to be nondecreasing in `k1` (more stiffness never lowers the
//! certified rate when `k2` is free); `k1 = 0` when the open loop already reaches `R`
//! (`EI* > 0`); otherwise the bisection on `k1` keeps a `k1_lo` with `f < R` and a `k1_hi`
//! with `f ≥ R` and stops when `k1_hi < 1.02·k1_lo`, so the returned `k1_hi` lies in
//! `[k1*, 1.02·k1*)`. The returned gains are always re-certified: whatever
//! the shape of `f`, the answer's certificate is a verified one.
//!
//! When `f(k1_max) < R` no gains within the limits reach `R`: the refusal gives the best
//! rate found, `f(k1_max)`.
//!
//! # What makes it fast
//!
//! A full robust certificate (branch and bound to its tolerance) costs tens of per-plant
//! checks; the lowest per-plant rate over the box's corners and centre, `U(k1, k2)`
//! ([`RobustCertifier::rate_bound`](super::RobustCertifier::rate_bound)), costs a few, and
//! bounds the certified rate from above. So:
//!
//! - "does `k1` reach `R`" maximises `U` over `k2` (the same grid and golden section) and
//!   answers **no** when even that maximum is below `R` (to within [`BOUND_SLACK`]: no
//!   `k2` can certify more than `U`); otherwise it asks the certifier, with the early stop
//!   of [`RobustCertifier::required_rate`](super::RobustCertifier::required_rate), at the
//!   `k2` of largest `U`, and only when that fails runs the quick pass and the full `k2`
//!   search;
//! - the full `k2` search certifies its grid points in decreasing order of `U` and skips a
//!   point whose `U` is below the best certified rate already found (it cannot beat it),
//!   so it picks the same grid point as certifying every one would.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::stability::RobustCertificate;
use crate::stability::golden_section;
use crate::stability::rules::TuningRules;

/// Points of the `k2` grid before golden-section refinement.
pub const K2_GRID: usize = 17;

/// The relative accuracy of `k1`: the answer is within this factor of the smallest `k1`.
pub const K1_ACCURACY: f64 = 1.02;

/// Designed gains and their certificate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Design {
    /// Proportional gain.
    pub k1: f64,
    /// Derivative gain.
    pub k2: f64,
    /// The certified robust V-rate at `(k1, k2)`.
    pub rate: f64,
    /// The robust certificate at `(k1, k2)`.
    pub certificate: RobustCertificate,
    /// The tuning rules ([`rules`](super::rules)) at the rate asked for, checked at
    /// `(k1, k2)`, when the caller knows the plant box ([`Scenario::design`](crate::scenario::Scenario::design) does).
    pub rules: Option<TuningRules>,
}

/// Why no gains within the limits reach the rate asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The largest certified rate found within the limits.
    pub best_rate: f64,
    /// The gains of that rate.
    pub best_gains: (f64, f64),
}

/// Relative allowance on the per-plant bound `U`: the certified rate never exceeds `U` by
/// more than the tight check's own back-off (`10⁻⁴`), so `U < (1 − BOUND_SLACK)·R` proves
/// that no `k2` reaches `R`, and a grid point with `(1 + BOUND_SLACK)·U` below the best
/// certified rate cannot beat it.
pub const BOUND_SLACK: f64 = 1e-3;

/// Golden-section steps of the `k2` refinement.
const K2_STEPS: usize = 12;

/// The design (see the [module docs](self)). `certify(k1, k2, required)` is the robust
/// certificate of the loop as configured with gains `(k1, k2)`, which may stop early
/// (uncertified) once a plant below `required` is found
/// ([`RobustCertifier::required_rate`](super::RobustCertifier::required_rate));
/// `bound(k1, k2)` its per-plant upper bound
/// ([`RobustCertifier::rate_bound`](super::RobustCertifier::rate_bound)).
///
/// # Errors
/// [`Error::InvalidParameter`] naming `rate`, `k1_max` or `k2_max` when not finite and > 0;
/// whatever `certify` or `bound` return. `Ok(Err(refusal))` when no gains within the limits
/// reach `rate`.
pub fn design_gains(
    rate: f64,
    k1_max: f64,
    k2_max: f64,
    certify: impl Fn(f64, f64, f64) -> Result<RobustCertificate>,
    bound: impl Fn(f64, f64) -> Result<f64>,
) -> Result<std::result::Result<Design, Refusal>> {
    crate::error::require_positive("rate", rate)?;
    crate::error::require_positive("k1_max", k1_max)?;
    crate::error::require_positive("k2_max", k2_max)?;
    // While bisecting only "does it reach `rate`" matters: the certifier may stop at the
    // first plant below it. The k2 maximisation asks for the full search (required 0).
    let rate_at = |k1: f64, k2: f64, enough: bool| -> Result<f64> {
        let c = certify(k1, k2, if enough { rate } else { 0.0 })?;
        Ok(if c.certified { c.rate } else { 0.0 })
    };
    let step = k2_max / (K2_GRID - 1) as f64;
    let grid = |j: usize| if j + 1 == K2_GRID { k2_max } else { j as f64 * step };
    // Golden section of `f` on the grid cell either side of `k2`, keeping `best`.
    let refine = |k2: f64, mut best: (f64, f64), f: &dyn Fn(f64) -> Result<f64>| -> Result<(f64, f64)> {
        let (a, b) = ((k2 - step).max(0.0), (k2 + step).min(k2_max));
        let failure = std::cell::Cell::new(None);
        let g = |x: f64| match f(x) {
            Ok(r) => r,
            Err(e) => {
                failure.set(Some(e));
                f64::NEG_INFINITY
            }
        };
        for (x, r) in golden_section(a, b, K2_STEPS, |x, y| x > y, g) {
            if r > best.1 {
                best = (x, r);
            }
        }
        match failure.take() {
            Some(e) => Err(e),
            None => Ok(best),
        }
    };
    // The bound U at every grid point of k1.
    let bounds = |k1: f64| -> Result<Vec<f64>> { (0..K2_GRID).map(|j| bound(k1, grid(j))).collect() };
    // The best k2 at k1, or (when `enough`) the first k2 found that reaches `rate`.
    let best_k2 = |k1: f64, enough: bool, u: &[f64]| -> Result<(f64, f64)> {
        if enough {
            // The quick pass: the yes-or-no question at every grid point that may reach it.
            for j in 0..K2_GRID {
                if (1.0 + BOUND_SLACK) * u[j] < rate {
                    continue;
                }
                let r = rate_at(k1, grid(j), true)?;
                if r >= rate {
                    return Ok((grid(j), r));
                }
            }
        }
        // The full pass: certified rates on the grid in decreasing order of U, skipping the
        // points U shows cannot beat the best so far (ties go to the smaller k2, as an
        // ascending scan keeps them), then golden section around the best.
        let mut order: Vec<usize> = (0..K2_GRID).collect();
        order.sort_by(|&a, &b| u[b].total_cmp(&u[a]).then(a.cmp(&b)));
        let mut best = (0usize, f64::NEG_INFINITY);
        for j in order {
            if best.1 > 0.0 && (1.0 + BOUND_SLACK) * u[j] < best.1 {
                continue;
            }
            let r = rate_at(k1, grid(j), false)?;
            if r > best.1 || (r == best.1 && j < best.0) {
                best = (j, r);
            }
        }
        let best = (grid(best.0), best.1);
        if best.1 > 0.0 { refine(best.0, best, &|k2| rate_at(k1, k2, false)) } else { Ok(best) }
    };
    let reaches = |k1: f64| -> Result<bool> {
        let u = bounds(k1)?;
        let (j, top) =
            (0..K2_GRID).map(|j| (j, u[j])).fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        let (k2, top) = refine(grid(j), (grid(j), top), &|k2| bound(k1, k2))?;
        if top < (1.0 - BOUND_SLACK) * rate {
            return Ok(false);
        }
        if rate_at(k1, k2, true)? >= rate {
            return Ok(true);
        }
        Ok(best_k2(k1, true, &u)?.1 >= rate)
    };
    if !reaches(k1_max)? {
        let top = best_k2(k1_max, false, &bounds(k1_max)?)?;
        return Ok(Err(Refusal { best_rate: top.1.max(0.0), best_gains: (k1_max, top.0) }));
    }
    // k1 = 0 when the open loop already reaches the rate (EI* > 0 and enough damping).
    let k1 = if reaches(0.0)? {
        0.0
    } else {
        let (mut lo, mut hi) = (0.0, k1_max);
        // Bracket from above in factors of 2: a small k1* is found in few steps.
        while hi > 1e-6 * k1_max && reaches(0.5 * hi)? {
            hi *= 0.5;
        }
        if hi > 1e-6 * k1_max {
            lo = 0.5 * hi;
        }
        while hi > K1_ACCURACY * lo && hi - lo > 1e-9 * k1_max {
            let mid = if lo > 0.0 { (lo * hi).sqrt() } else { 0.5 * hi };
            if reaches(mid)? {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        hi
    };
    let at_hi = best_k2(k1, false, &bounds(k1)?)?;
    let certificate = certify(k1, at_hi.0, 0.0)?;
    if !(certificate.certified && certificate.rate >= rate) {
        return Err(Error::Unsupported("the designed gains did not re-certify".into()));
    }
    Ok(Ok(Design { k1, k2: at_hi.0, rate: certificate.rate, certificate, rules: None }))
}
