//! Tuning rules: closed-form sufficient conditions on `(k1, k2)`, in terms of the plant box
//! and the uncertainty bound, for a V-rate of at least `R`
//! ([theory §13](crate::theory#13-tuning-rules)).
//!
//! # What they cover
//!
//! The **continuous, unsaturated** PD loop (eq. 15) on every plant of the box, every
//! admissible `h`: the claim of the robust certificate's `rate`. With offsets the decay is
//! towards the input-to-state floor of
//! [theory §8.2](crate::theory#82-offsets-an-input-to-state-bound), which the rules do not
//! compute: the robust certificate (`v_inf` of each cell) reports it. A zero-order hold or a torque limit is not covered: a sampled or saturated
//! loop with exact parameters goes through [`design`](super::design), whose certificate is
//! then the loop certificate itself; over a box with intervals such loops are refused.
//!
//! # The rules
//!
//! Per component the error dynamics under the PD law (eqs. 12, 15) are
//! `ë + a1 ė + a0 e = b2 w`, `a0 = (EI* + c*k1)/I_p`, `a1 = (b + c*k2)/I_p`,
//! `b2 = (2/l)/I_p`, with `w` in the class `‖w‖ ≤ η1‖e‖ + η2‖ė‖` (stacked norms; a `Both`
//! class `(η1, η2)` is read as `Sum(η1/2, η2/2)`, since `min(a, b) ≤ (a + b)/2`; a
//! per-component class through the stacked class it implies). From the box take the
//! worst cases (each over every segment and every corner; `EI* = EI/l − lc/2`,
//! `c* = lc/EI` are monotone in `EI, c, l`):
//!
//! ```text
//! I_lo, I_hi, b_lo, b_hi,   EI*_lo = EI_lo/l_hi − l_hi c_hi/2,   c*_lo = l_lo c_lo/EI_hi,   c*_hi = l_hi c_hi/EI_lo,
//! β = 2/(l_lo I_lo)  (the largest b2).
//! ```
//!
//! Choose any `ν ≥ 0` and put `λ = R/2 + ν`. The gains satisfy the rules when
//!
//! ```text
//! (R1)  X = (b_lo + c*_lo k2)/I_hi − R − ν − βη2 ≥ 0                         (enough damping),
//! (R2)  μ = λ² + min(m/I_lo, m/I_hi) > 0,   m = EI*_lo − λ b_hi + min(c*_lo x, c*_hi x),   x = k1 − λ k2,
//! (R3)  β²(η1 + λη2)² ≤ 4 X ν μ                                              (room for h).
//! ```
//!
//! With `η1 = η2 = 0`, `ν = 0` and (R3) is void: **`k2 ≥ (R I_hi − b_lo)/c*_lo`** and
//! **`k1 > λk2 + x*`**, `x* = t/c*_lo` if `t ≥ 0` else `t/c*_hi`,
//! `t = λ b_hi − EI*_lo − λ² I_lo` (`λ = R/2`): a lower bound on `k1` that grows with
//! `k2`, so at a given `k1` the admissible `k2` form a window. For a single plant these two
//! are exactly "both poles of the closed loop have real part ≤ −R/2", so the rules are
//! tight there. In general (R3) gives `μ ≥ β²(η1 + λη2)²/(4Xν)`, which (R2) turns into the
//! same kind of bound, `k1 ≥ λk2 + x`, with `x` from `t = m_req − EI*_lo + λ b_hi`,
//! `m_req = r·I_hi` (`r ≥ 0`) or `r·I_lo` (`r < 0`), `r = β²(η1 + λη2)²/(4Xν) − λ²`.
//!
//! # Why they hold
//!
//! With `s = ė + λe` and `V = Σ_k s_k² + μ_k e_k²` (`μ_k = a0 − λa1 + λ²` of the component's
//! plant, which (R2) bounds below by `μ`), `ṡ = −(a1 − λ)s − μ_k e + b2 w` and the cross
//! terms cancel:
//!
//! ```text
//! V̇ + R V = −2(a1 − R − ν) s² − 2ν μ_k e² + 2 b2 s w    per component.
//! ```
//!
//! Summed, `Σ 2b2 s_k w_k ≤ 2β‖s‖‖w‖` and `‖w‖ ≤ η1‖e‖ + η2(‖s‖ + λ‖e‖)`, so
//! `V̇ + RV ≤ −2(X‖s‖² − β(η1 + λη2)‖s‖‖e‖ + νμ‖e‖²) ≤ 0` by (R1)–(R3), and `V ≻ 0` by (R2):
//! `V(t) ≤ e^{−Rt} V(0)`. The worst cases are sound because `a1 ≥ (b_lo + c*_lo k2)/I_hi`,
//! `b2 ≤ β`, and `(EI* + c*k1 − λ(b + c*k2))/I_p ≥ min(m/I_lo, m/I_hi)` over the box (the
//! numerator is affine in `EI*, b, c*` and smallest at `EI*_lo`, `b_hi` and the `c*` end
//! the sign of `x` picks).
//!
//! This is the fixed-structure `P = [[μ_k + λ², λ], [λ, 1]]` per unit of `e, ė` (the
//! paper's eq. (19) `V` has the same shape, `γ`, `β` playing `λ`, 1). `μ_k` is each plant's
//! own: the parameters are constant, so this `V` is a Lyapunov function of every plant of
//! the box, but not one `P` shared by a cell as the robust certificate's
//! ([`RobustCertifier`](super::RobustCertifier)) is. The two are separate arguments: at its
//! default tolerance the robust certificate may report a rate somewhat below `R` for gains
//! the rules admit, while the rules' own claim stands by the proof above.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::{SegmentBox, UncertaintyBound};
use crate::stability::golden_section;

/// What the rules cover, as reported in `holds_for`.
pub const HOLDS_FOR: &str = "continuous unsaturated loop";

/// The worst-case plant quantities the rules read (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorstCase {
    /// `[I_lo, I_hi]`.
    pub inertia: [f64; 2],
    /// `[b_lo, b_hi]`.
    pub damping: [f64; 2],
    /// `[c*_lo, c*_hi]`, `c* = lc/EI` (eq. 5).
    pub c_star: [f64; 2],
    /// `EI*_lo = EI_lo/l_hi − l_hi c_hi/2` (eq. 4).
    pub ei_star_lo: f64,
    /// `β = 2/(l_lo I_lo)`, the largest gain of `h` into the acceleration.
    pub b2_max: f64,
    /// `η1` of the `Sum` reading of the class.
    pub eta1: f64,
    /// `η2` of the `Sum` reading of the class.
    pub eta2: f64,
}

impl WorstCase {
    /// The worst cases over the segment boxes `boxes` (one per segment, as
    /// [`ParameterBox::segment_box`](crate::model::ParameterBox::segment_box) gives them) and
    /// the class `bound`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `segments` when `boxes` is empty.
    pub fn new(boxes: &[SegmentBox], bound: &UncertaintyBound) -> Result<Self> {
        if boxes.is_empty() {
            return Err(Error::invalid("segments", 0.0, "at least one segment box is needed"));
        }
        let lo = |f: &dyn Fn(&SegmentBox) -> f64| boxes.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = |f: &dyn Fn(&SegmentBox) -> f64| boxes.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        let sum = if bound.is_zero() { UncertaintyBound::zero() } else { bound.stacked().as_sum() };
        let (eta1, eta2) = if sum.is_zero() { (0.0, 0.0) } else { (sum.eta1(), sum.eta2()) };
        Ok(WorstCase {
            inertia: [lo(&|b| b[0][0]), hi(&|b| b[0][1])],
            damping: [lo(&|b| b[1][0]), hi(&|b| b[1][1])],
            c_star: [lo(&|b| b[4][0] * b[2][0] / b[3][1]), hi(&|b| b[4][1] * b[2][1] / b[3][0])],
            ei_star_lo: lo(&|b| b[3][0] / b[4][1] - 0.5 * b[4][1] * b[2][1]),
            b2_max: hi(&|b| 2.0 / (b[4][0] * b[0][0])),
            eta1,
            eta2,
        })
    }

    /// `Z = β(η1 + λη2)`, the coupling (R3) must make room for.
    fn coupling(&self, lambda: f64) -> f64 {
        self.b2_max * (self.eta1 + lambda * self.eta2)
    }

    /// `X` of (R1).
    fn damping_margin(&self, rate: f64, nu: f64, k2: f64) -> f64 {
        (self.damping[0] + self.c_star[0] * k2) / self.inertia[1] - rate - nu - self.b2_max * self.eta2
    }

    /// `μ` of (R2).
    fn mu(&self, lambda: f64, k1: f64, k2: f64) -> f64 {
        let x = k1 - lambda * k2;
        let m = self.ei_star_lo - lambda * self.damping[1] + (self.c_star[0] * x).min(self.c_star[1] * x);
        lambda * lambda + (m / self.inertia[0]).min(m / self.inertia[1])
    }

    /// `true` when `(k1, k2)` satisfy (R1)–(R3) at `ν` for rate `rate`.
    pub fn holds(&self, rate: f64, nu: f64, k1: f64, k2: f64) -> bool {
        let lambda = 0.5 * rate + nu;
        let (x, mu, z) = (self.damping_margin(rate, nu, k2), self.mu(lambda, k1, k2), self.coupling(lambda));
        nu >= 0.0 && x >= 0.0 && mu > 0.0 && z * z <= 4.0 * x * nu * mu
    }

    /// The smallest `k1` (an infimum) the rules admit at `(k2, ν)`: `λk2 + x` (module docs);
    /// `+∞` when (R1) fails or (R3) cannot hold.
    pub fn k1_required(&self, rate: f64, nu: f64, k2: f64) -> f64 {
        let lambda = 0.5 * rate + nu;
        let (x, z) = (self.damping_margin(rate, nu, k2), self.coupling(lambda));
        let [c_lo, c_hi] = self.c_star;
        if !(x >= 0.0 && c_lo > 0.0) || (z > 0.0 && !(x * nu > 0.0)) {
            return f64::INFINITY;
        }
        let mu_req = if z > 0.0 { z * z / (4.0 * x * nu) } else { 0.0 };
        let r = mu_req - lambda * lambda;
        let m_req = r * if r >= 0.0 { self.inertia[1] } else { self.inertia[0] };
        let t = m_req - self.ei_star_lo + lambda * self.damping[1];
        let shift = if t >= 0.0 { t / c_lo } else { t / c_hi };
        (lambda * k2 + shift).max(0.0)
    }

    /// The smallest `k2` (R1) admits at `ν`: `(I_hi(R + ν + βη2) − b_lo)/c*_lo`, at least 0.
    pub fn k2_required(&self, rate: f64, nu: f64) -> f64 {
        let need = self.inertia[1] * (rate + nu + self.b2_max * self.eta2) - self.damping[0];
        if need <= 0.0 {
            0.0
        } else if self.c_star[0] > 0.0 {
            need / self.c_star[0]
        } else {
            f64::INFINITY
        }
    }
}

/// The rules at rate `R` and what they say about given gains: the `"rules"` object of
/// `flexarm design --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TuningRules {
    /// What the rules cover: [`HOLDS_FOR`].
    pub holds_for: String,
    /// The V-rate `R` they guarantee.
    pub rate: f64,
    /// The worst cases of the box they read.
    pub worst_case: WorstCase,
    /// The `ν` the numbers below use: the one of the smallest `k1_min` (0 without `h`).
    pub nu: f64,
    /// `λ = R/2 + ν`.
    pub lambda: f64,
    /// The smallest `k1` the rules admit with `k2 ≤` the limit (an infimum), `None` when
    /// they admit none.
    pub k1_min: Option<f64>,
    /// The `k2` window `[k2_min, k2_max]` the rules admit at the checked `k1` (`None` when
    /// empty; it is an interval, see [theory §13](crate::theory#13-tuning-rules)).
    pub k2_min: Option<f64>,
    /// The upper end of that window (at most the limit).
    pub k2_max: Option<f64>,
    /// The gains checked.
    pub k1: f64,
    /// The gains checked.
    pub k2: f64,
    /// `true` when `(k1, k2)` satisfy (R1)–(R3) at `ν`.
    pub satisfied: bool,
}

/// Steps of the golden-section searches.
const STEPS: usize = 60;
/// Grid points of the `ν` search.
const NU_GRID: usize = 32;

impl TuningRules {
    /// The rules for `worst` at rate `rate`, with `k2 ≤ k2_limit`, checked at `(k1, k2)`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `rate`, `k2_limit`, `k1` or `k2` when not finite
    /// and > 0 (≥ 0 for the gains).
    pub fn new(worst: WorstCase, rate: f64, k2_limit: f64, k1: f64, k2: f64) -> Result<Self> {
        crate::error::require_positive("rate", rate)?;
        crate::error::require_positive("k2_limit", k2_limit)?;
        crate::error::require_non_negative("k1", k1)?;
        crate::error::require_non_negative("k2", k2)?;
        // The smallest k1 at ν: k1_required is quasi-convex in k2 (its sublevel sets are the
        // windows), so golden section on [k2_required, k2_limit] finds its minimum.
        let k1_min_at = |nu: f64| -> (f64, f64) {
            let lo = worst.k2_required(rate, nu);
            if !(lo <= k2_limit) {
                return (f64::INFINITY, lo);
            }
            let f = |k2: f64| worst.k1_required(rate, nu, k2);
            let mut best = (f(lo), lo);
            for (k2, v) in golden_section(lo, k2_limit, STEPS, |a, b| a < b, f) {
                if v < best.0 {
                    best = (v, k2);
                }
            }
            if f(k2_limit) < best.0 {
                best = (f(k2_limit), k2_limit);
            }
            best
        };
        let coupled = worst.coupling(0.5 * rate) > 0.0;
        let nu_max = (worst.damping_margin(rate, 0.0, k2_limit)).max(0.0);
        let mut best = if coupled { (f64::INFINITY, 0.0) } else { (k1_min_at(0.0).0, 0.0) };
        if coupled && nu_max > 0.0 {
            let at = |j: usize| nu_max * (j as f64 + 0.5) / NU_GRID as f64;
            for j in 0..NU_GRID {
                let v = k1_min_at(at(j)).0;
                if v < best.0 {
                    best = (v, at(j));
                }
            }
            let step = nu_max / NU_GRID as f64;
            let (a, b) = ((best.1 - step).max(0.0), (best.1 + step).min(nu_max));
            for (nu, v) in golden_section(a, b, STEPS, |x, y| x < y, |nu| k1_min_at(nu).0) {
                if v < best.0 {
                    best = (v, nu);
                }
            }
        }
        let nu = best.1;
        let k1_min = best.0.is_finite().then_some(best.0);
        let (k2_min, k2_max) = window(&worst, rate, nu, k1, k2_limit, k1_min_at(nu).1);
        Ok(TuningRules {
            holds_for: HOLDS_FOR.to_owned(),
            rate,
            worst_case: worst,
            nu,
            lambda: 0.5 * rate + nu,
            k1_min,
            k2_min,
            k2_max,
            k1,
            k2,
            satisfied: worst.holds(rate, nu, k1, k2),
        })
    }
}

/// The `k2` window at `(k1, ν)` within `[0, k2_limit]`, grown from `inside` (the `k2` of the
/// smallest `k1_required`) by bisection on both sides; the ends are admitted points.
fn window(w: &WorstCase, rate: f64, nu: f64, k1: f64, k2_limit: f64, inside: f64) -> (Option<f64>, Option<f64>) {
    let ok = |k2: f64| w.holds(rate, nu, k1, k2);
    if !(inside <= k2_limit && ok(inside)) {
        // The smallest k1 is an infimum: at it, try the admitted side of the minimiser.
        return (None, None);
    }
    let edge = |mut good: f64, mut bad: f64| {
        for _ in 0..STEPS {
            let mid = 0.5 * (good + bad);
            if ok(mid) {
                good = mid;
            } else {
                bad = mid;
            }
        }
        good
    };
    let lo = if ok(0.0) { 0.0 } else { edge(inside, 0.0) };
    let hi = if ok(k2_limit) { k2_limit } else { edge(inside, k2_limit) };
    (Some(lo), Some(hi))
}
