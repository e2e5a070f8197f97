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
//!
//! # Per segment and per component
//!
//! A uniform arm (every segment equal in the box) gets one `(k1, k2)` for every component, by
//! the search above ([`design_gains`]). A non-uniform arm gets one pair per class of equal
//! segments ([`design_segment_gains`]), minimising the largest `k1`:
//!
//! - the bisection is on the level `L`, every segment at `k1 = L` (more stiffness never
//!   lowers a rate when `k2` is free, as above);
//! - at each `L`, each segment's `k2` maximises that segment's own bound `U_i(L, k2)`, the
//!   lowest own rate over its box's corners and centre
//!   ([`RobustCertifier::segment_rate_bounds`](super::RobustCertifier::segment_rate_bounds)):
//!   the segments share σ and the multiplier, so they do not decouple exactly, but each
//!   `U_i` bounds the joint rate and depends only on segment `i`'s gains; `L` reaches `R`
//!   when every `U_i ≥ (1 − BOUND_SLACK)·R` and the robust certificate of the whole loop at
//!   those gains certifies `R`, jointly;
//! - at the `L` found, each segment whose bound leaves room gets the smallest `k1_i ≤ L`
//!   (within 2 %) whose own bound still reaches `R/(1 − ROBUST_TOLERANCE)`, kept only when
//!   the joint certificate still certifies `R`.
//!
//! What is minimal: the largest `k1` lies within 2 % of the smallest level at which the
//! bound-steered `k2` certify `R` jointly; no other choice of the `k2_i` is tried at a level
//! (a joint search over `k2` vectors grows with the number of segments), so a level at
//! which some other `k2` vector would certify is not found. The lowered `k1_i` of the other
//! segments are not minimal jointly (their margin is the tolerance above). The returned
//! gains are always re-certified.
//!
//! Per component (`θ ≠ q` allowed, [`DesignOptions::per_component`]): the two components
//! of a segment share its plant coefficients (eq. 12) and the robust certificate verifies
//! them in one stacked class with one multiplier, so their bounds are the same function of
//! their gains and the search over both is the per-segment search; it is run as such (on
//! every class, a uniform arm's one included), and gives `θ = q` rows.

use serde::{Deserialize, Serialize};

use crate::control::Gains;
use crate::error::{Error, Result};
use crate::stability::RobustCertificate;
use crate::stability::golden_section;
use crate::stability::robust::ROBUST_TOLERANCE;
use crate::stability::rules::TuningRules;

/// Points of the `k2` grid before golden-section refinement.
pub const K2_GRID: usize = 17;

/// The relative accuracy of `k1`: the answer is within this factor of the smallest `k1`.
pub const K1_ACCURACY: f64 = 1.02;

/// What a design is asked for: the V-rate, the gain limits, and whether each component
/// may get its own gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignOptions {
    /// The V-rate `R` to certify.
    pub rate: f64,
    /// The largest `k1` allowed.
    pub k1_max: f64,
    /// The largest `k2` allowed.
    pub k2_max: f64,
    /// One `(k1, k2)` per component of every segment instead of one per segment.
    pub per_component: bool,
}

impl DesignOptions {
    /// Rate `rate` with `k1 ≤ k1_max`, `k2 ≤ k2_max`, one pair per segment (per class of
    /// equal segments).
    pub fn new(rate: f64, k1_max: f64, k2_max: f64) -> Self {
        DesignOptions { rate, k1_max, k2_max, per_component: false }
    }

    /// The same, with one pair per component when `per_component`.
    pub fn per_component(self, per_component: bool) -> Self {
        DesignOptions { per_component, ..self }
    }
}

/// Designed gains and their certificate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Design {
    /// Proportional gain: the largest `k1` of any component (the gain when uniform).
    pub k1: f64,
    /// Derivative gain: the largest `k2` of any component (the gain when uniform).
    pub k2: f64,
    /// The designed gains, per segment and component.
    pub gains: Gains,
    /// The certified robust V-rate at `gains`.
    pub rate: f64,
    /// The robust certificate at `gains`.
    pub certificate: RobustCertificate,
    /// The tuning rules ([`rules`](super::rules)) at the rate asked for, checked at
    /// `(k1, k2)`, when the caller knows the plant box ([`Scenario::design`](crate::scenario::Scenario::design) does)
    /// and the gains are uniform (the rules are for one pair).
    pub rules: Option<TuningRules>,
}

/// Why no gains within the limits reach the rate asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The largest certified rate found within the limits.
    pub best_rate: f64,
    /// The gains of that rate.
    pub best_gains: Gains,
    /// When no gains within the limits certified any rate: why the certificate at
    /// `best_gains` refused (a start outside every region of a saturated loop, say), so the
    /// message need not leave the user with "the largest certifiable rate is 0".
    pub why: Option<String>,
}

impl Refusal {
    /// The one-line reason, as `flexarm design` and the bindings give it: the limits, the
    /// rate asked for, the largest certifiable rate and its gains (one number each when
    /// uniform, `[θ, q]` rows per segment otherwise).
    pub fn message(&self, options: &DesignOptions) -> String {
        let gains = match self.best_gains.as_uniform() {
            Some((k1, k2)) => format!("k1 = {k1}, k2 = {k2:.6}"),
            None => format!("k1 = {:?}, k2 = {:?}", self.best_gains.k1_rows(), self.best_gains.k2_rows()),
        };
        let why = self.why.as_deref().map_or_else(String::new, |w| format!("; at those gains: {w}"));
        format!(
            "no gains with k1 <= {} and k2 <= {} certify rate {}; the largest certifiable rate is {:.6} ({gains}){why}",
            options.k1_max, options.k2_max, options.rate, self.best_rate
        )
    }
}

/// Relative allowance on the per-plant bound `U`: the certified rate never exceeds `U` by
/// more than the tight check's own back-off (`10⁻⁴`), so `U < (1 − BOUND_SLACK)·R` proves
/// that no `k2` reaches `R`, and a grid point with `(1 + BOUND_SLACK)·U` below the best
/// certified rate cannot beat it.
pub const BOUND_SLACK: f64 = 1e-3;

/// Golden-section steps of the `k2` refinement.
const K2_STEPS: usize = 12;

/// The `k2` grid of [`K2_GRID`] points on `[0, k2_max]` and its golden-section refinement.
#[derive(Clone, Copy)]
struct K2Search {
    k2_max: f64,
    step: f64,
}

impl K2Search {
    fn new(k2_max: f64) -> Self {
        K2Search { k2_max, step: k2_max / (K2_GRID - 1) as f64 }
    }

    /// Grid point `j` (the last one exactly `k2_max`).
    fn at(&self, j: usize) -> f64 {
        if j + 1 == K2_GRID { self.k2_max } else { j as f64 * self.step }
    }

    /// Golden section of `f` on the grid cell either side of `k2`, keeping `best`.
    fn refine(&self, k2: f64, mut best: (f64, f64), f: &dyn Fn(f64) -> Result<f64>) -> Result<(f64, f64)> {
        let (a, b) = ((k2 - self.step).max(0.0), (k2 + self.step).min(self.k2_max));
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
    }

    /// The grid point of largest `u` (the first of equals), refined on `f`: `(k2, f(k2))`.
    fn maximise(&self, u: &[f64], f: &dyn Fn(f64) -> Result<f64>) -> Result<(f64, f64)> {
        let (j, top) = u.iter().copied().enumerate().fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        self.refine(self.at(j), (self.at(j), top), f)
    }
}

/// The smallest `k1 ∈ [0, k1_max]` (within [`K1_ACCURACY`]) that `reaches`, taking
/// `reaches` nondecreasing in `k1`: `None` when `k1_max` does not reach, 0 when 0 does,
/// otherwise the upper end `hi` of a bisection keeping `reaches(hi)`.
fn smallest_k1(k1_max: f64, reaches: &dyn Fn(f64) -> Result<bool>) -> Result<Option<f64>> {
    if !reaches(k1_max)? {
        return Ok(None);
    }
    if reaches(0.0)? {
        return Ok(Some(0.0));
    }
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
    Ok(Some(hi))
}

fn check_limits(rate: f64, k1_max: f64, k2_max: f64) -> Result<()> {
    crate::error::require_positive("rate", rate)?;
    crate::error::require_positive("k1_max", k1_max)?;
    crate::error::require_positive("k2_max", k2_max)?;
    Ok(())
}

/// The design of one `(k1, k2)` for every component of `segments` segments (see the
/// [module docs](self)). `certify(k1, k2, required)` is the robust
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
    segments: usize,
    certify: impl Fn(f64, f64, f64) -> Result<RobustCertificate>,
    bound: impl Fn(f64, f64) -> Result<f64>,
) -> Result<std::result::Result<Design, Refusal>> {
    check_limits(rate, k1_max, k2_max)?;
    // While bisecting only "does it reach `rate`" matters: the certifier may stop at the
    // first plant below it. The k2 maximisation asks for the full search (required 0).
    let rate_at = |k1: f64, k2: f64, enough: bool| -> Result<f64> {
        let c = certify(k1, k2, if enough { rate } else { 0.0 })?;
        Ok(if c.certified { c.rate } else { 0.0 })
    };
    let k2s = K2Search::new(k2_max);
    let grid = |j: usize| k2s.at(j);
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
        if best.1 > 0.0 { k2s.refine(best.0, best, &|k2| rate_at(k1, k2, false)) } else { Ok(best) }
    };
    let reaches = |k1: f64| -> Result<bool> {
        let u = bounds(k1)?;
        let (k2, top) = k2s.maximise(&u, &|k2| bound(k1, k2))?;
        if top < (1.0 - BOUND_SLACK) * rate {
            return Ok(false);
        }
        if rate_at(k1, k2, true)? >= rate {
            return Ok(true);
        }
        Ok(best_k2(k1, true, &u)?.1 >= rate)
    };
    let Some(k1) = smallest_k1(k1_max, &reaches)? else {
        let top = best_k2(k1_max, false, &bounds(k1_max)?)?;
        let best_gains = Gains::uniform(segments, k1_max, top.0)?;
        return Ok(Err(Refusal { best_rate: top.1.max(0.0), best_gains, why: None }));
    };
    let u = bounds(k1)?;
    let best = best_k2(k1, false, &u)?.0;
    let (k2, certificate) = match recertified(rate, |required| certify(k1, best, required)) {
        Ok(c) => (best, c),
        // The k2 of largest rate by the full search (to its tolerance) does not reach the
        // rate: the bisection's does (the k2 of largest U, or the quick pass's).
        Err(_) => {
            let (top, _) = k2s.maximise(&u, &|k2| bound(k1, k2))?;
            let k2 = if rate_at(k1, top, true)? >= rate { top } else { best_k2(k1, true, &u)?.0 };
            (k2, recertified(rate, |required| certify(k1, k2, required))?)
        }
    };
    let gains = Gains::uniform(segments, k1, k2)?;
    Ok(Ok(Design { k1, k2, gains, rate: certificate.rate, certificate, rules: None }))
}

/// The certificate of the designed gains: the full search, or, when its tolerance stops it
/// below `rate`, the search asked for `rate` (which refines until it certifies it, as the
/// bisection's did).
fn recertified(rate: f64, certify: impl Fn(f64) -> Result<RobustCertificate>) -> Result<RobustCertificate> {
    let full = certify(0.0)?;
    if full.certified && full.rate >= rate {
        return Ok(full);
    }
    let asked = certify(rate)?;
    if asked.certified && asked.rate >= rate {
        return Ok(asked);
    }
    Err(Error::Unsupported("the designed gains did not re-certify".into()))
}

/// Which segments share one designed `(k1, k2)`: the unknowns of [`design_segment_gains`].
#[derive(Debug, Clone, PartialEq)]
pub struct GainPattern {
    /// Per segment, its class (segments equal in the box share one), numbered from 0 in
    /// order of first appearance.
    class: Vec<usize>,
}

impl GainPattern {
    /// One pair per class of segments: `class[i]` is segment `i`'s class, numbered from 0
    /// in order of first appearance.
    ///
    /// # Errors
    /// [`Error::NoSegments`] for no segment; [`Error::InvalidParameter`] (field `class[i]`)
    /// when the classes are not numbered so.
    pub fn new(class: Vec<usize>) -> Result<Self> {
        if class.is_empty() {
            return Err(Error::NoSegments);
        }
        let mut next = 0;
        for (i, &c) in class.iter().enumerate() {
            if c > next {
                return Err(Error::invalid(format!("class[{i}]"), c as f64, "classes are numbered in order from 0"));
            }
            next = next.max(c + 1);
        }
        Ok(GainPattern { class })
    }

    /// The number of classes.
    pub fn classes(&self) -> usize {
        self.class.iter().max().map_or(0, |m| m + 1)
    }

    /// The gains with `k1[c]`, `k2[c]` on both components of every segment of class `c`,
    /// as per-component rows.
    ///
    /// # Errors
    /// As [`Gains::per_component`].
    pub fn gains(&self, k1: &[f64], k2: &[f64]) -> Result<Gains> {
        let rows = |k: &[f64]| self.class.iter().map(|&c| [k[c], k[c]]).collect::<Vec<_>>();
        Gains::per_component(&rows(k1), &rows(k2))
    }

    /// The first segment of class `c`.
    fn first(&self, c: usize) -> usize {
        self.class.iter().position(|&x| x == c).unwrap_or(0)
    }
}

/// The design of one `(k1, k2)` per class of segments (per component when the pattern says
/// so), minimising the largest `k1` (see the [module docs](self#per-segment-and-per-component)).
/// `certify(gains, required)` is the robust certificate of the loop as configured with
/// `gains` (stopping early as in [`design_gains`]); `bounds(gains)` the per-segment bounds
/// ([`RobustCertifier::segment_rate_bounds`](super::RobustCertifier::segment_rate_bounds)).
///
/// # Errors
/// As [`design_gains`].
pub fn design_segment_gains(
    rate: f64,
    k1_max: f64,
    k2_max: f64,
    pattern: &GainPattern,
    certify: impl Fn(&Gains, f64) -> Result<RobustCertificate>,
    bounds: impl Fn(&Gains) -> Result<Vec<f64>>,
) -> Result<std::result::Result<Design, Refusal>> {
    check_limits(rate, k1_max, k2_max)?;
    let classes = pattern.classes();
    let k2s = K2Search::new(k2_max);
    // Per class, its own bound when every class is at (k1[c], k2[c]).
    let own = |k1: &[f64], k2: &[f64]| -> Result<Vec<f64>> {
        let u = bounds(&pattern.gains(k1, k2)?)?;
        Ok((0..classes).map(|c| u[pattern.first(c)]).collect())
    };
    // Every class's own bound on the k2 grid at `k1`. A class's bound depends only on its
    // own k2, so one evaluation per grid point serves every class.
    let grid =
        |k1: &[f64]| -> Result<Vec<Vec<f64>>> { (0..K2_GRID).map(|j| own(k1, &vec![k2s.at(j); classes])).collect() };
    // Class `c`'s k2 of largest own bound at `k1`, and that bound, from the grid `u`.
    let best_k2 = |k1: &[f64], c: usize, u: &[Vec<f64>]| -> Result<(f64, f64)> {
        let column: Vec<f64> = u.iter().map(|g| g[c]).collect();
        k2s.maximise(&column, &|x: f64| -> Result<f64> { Ok(own(k1, &vec![x; classes])?[c]) })
    };
    let steer_one = |k1: &[f64], c: usize| -> Result<(f64, f64)> { best_k2(k1, c, &grid(k1)?) };
    let steer = |k1: &[f64]| -> Result<(Vec<f64>, Vec<f64>)> {
        let u = grid(k1)?;
        let best: Vec<(f64, f64)> = (0..classes).map(|c| best_k2(k1, c, &u)).collect::<Result<_>>()?;
        Ok(best.into_iter().unzip())
    };
    let certifies = |k1: &[f64], k2: &[f64], required: f64| -> Result<RobustCertificate> {
        certify(&pattern.gains(k1, k2)?, required)
    };
    // The k2 of level `k1` when the joint certificate certifies `rate` there.
    let reaching = |k1: &[f64]| -> Result<Option<Vec<f64>>> {
        let (k2, top) = steer(k1)?;
        if top.iter().any(|&u| u < (1.0 - BOUND_SLACK) * rate) {
            return Ok(None);
        }
        let c = certifies(k1, &k2, rate)?;
        Ok((c.certified && c.rate >= rate).then_some(k2))
    };
    let level = |l: f64| vec![l; classes];
    let Some(top_k1) = smallest_k1(k1_max, &|l| Ok(reaching(&level(l))?.is_some()))? else {
        let k1 = level(k1_max);
        let (k2, _) = steer(&k1)?;
        let c = certifies(&k1, &k2, 0.0)?;
        let best_rate = if c.certified { c.rate } else { 0.0 };
        return Ok(Err(Refusal { best_rate, best_gains: pattern.gains(&k1, &k2)?, why: None }));
    };
    let mut k1 = level(top_k1);
    let (mut k2, _) = steer(&k1)?;
    // The segments the level does not limit: the smallest k1 whose own bound keeps a
    // tolerance's margin over the rate, kept when the joint certificate still certifies it.
    if top_k1 > 0.0 {
        let margin = rate / (1.0 - ROBUST_TOLERANCE);
        let mut lowered = k1.clone();
        for c in 0..classes {
            let own_best = |x: f64| -> Result<bool> {
                let mut v = k1.clone();
                v[c] = x;
                Ok(steer_one(&v, c)?.1 >= margin)
            };
            if let Some(x) = smallest_k1(top_k1, &own_best)? {
                lowered[c] = x.min(top_k1);
            }
        }
        if lowered != k1 {
            if let Some(k2_lowered) = reaching(&lowered)? {
                (k1, k2) = (lowered, k2_lowered);
            }
        }
    }
    let gains = pattern.gains(&k1, &k2)?;
    let certificate = recertified(rate, |required| certify(&gains, required))?;
    let largest = |k: &[f64]| k.iter().copied().fold(0.0, f64::max);
    Ok(Ok(Design {
        k1: largest(gains.k1()),
        k2: largest(gains.k2()),
        gains,
        rate: certificate.rate,
        certificate,
        rules: None,
    }))
}
