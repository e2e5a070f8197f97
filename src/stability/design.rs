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

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::stability::RobustCertificate;
use crate::stability::golden_section;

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
}

/// Why no gains within the limits reach the rate asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The largest certified rate found within the limits.
    pub best_rate: f64,
    /// The gains of that rate.
    pub best_gains: (f64, f64),
}

/// The design (see the [module docs](self)). `certify(k1, k2, required)` is the robust
/// certificate of the loop as configured with gains `(k1, k2)`, which may stop early
/// (uncertified) once a plant below `required` is found
/// ([`RobustCertifier::required_rate`](super::RobustCertifier::required_rate)).
///
/// # Errors
/// [`Error::InvalidParameter`] naming `rate`, `k1_max` or `k2_max` when not finite and > 0;
/// whatever `certify` returns. `Ok(Err(refusal))` when no gains within the limits reach
/// `rate`.
pub fn design_gains(
    rate: f64,
    k1_max: f64,
    k2_max: f64,
    certify: impl Fn(f64, f64, f64) -> Result<RobustCertificate>,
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
    // The best k2 at k1, or (when `enough`) the first k2 found that reaches `rate`.
    let best_k2 = |k1: f64, enough: bool| -> Result<(f64, f64)> {
        let step = k2_max / (K2_GRID - 1) as f64;
        let grid = |j: usize| if j + 1 == K2_GRID { k2_max } else { j as f64 * step };
        if enough {
            // The quick pass: the yes-or-no question at every grid point.
            for j in 0..K2_GRID {
                let r = rate_at(k1, grid(j), true)?;
                if r >= rate {
                    return Ok((grid(j), r));
                }
            }
        }
        // The full pass: certified rates on the grid, golden section around the best.
        let mut best = (0.0, f64::NEG_INFINITY);
        for j in 0..K2_GRID {
            let r = rate_at(k1, grid(j), false)?;
            if r > best.1 {
                best = (grid(j), r);
            }
        }
        if best.1 > 0.0 {
            let (a, b) = ((best.0 - step).max(0.0), (best.0 + step).min(k2_max));
            let failure = std::cell::Cell::new(None);
            let f = |k2: f64| match rate_at(k1, k2, false) {
                Ok(r) => r,
                Err(e) => {
                    failure.set(Some(e));
                    f64::NEG_INFINITY
                }
            };
            for (k2, r) in golden_section(a, b, 12, |x, y| x > y, f) {
                if r > best.1 {
                    best = (k2, r);
                }
            }
            if let Some(e) = failure.take() {
                return Err(e);
            }
        }
        Ok(best)
    };
    let reaches = |k1: f64| -> Result<bool> { Ok(best_k2(k1, true)?.1 >= rate) };
    if !reaches(k1_max)? {
        let top = best_k2(k1_max, false)?;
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
    let at_hi = best_k2(k1, false)?;
    let certificate = certify(k1, at_hi.0, 0.0)?;
    if !(certificate.certified && certificate.rate >= rate) {
        return Err(Error::Unsupported("the designed gains did not re-certify".into()));
    }
    Ok(Ok(Design { k1, k2: at_hi.0, rate: certificate.rate, certificate }))
}
