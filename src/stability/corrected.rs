//! Corrected conditions for the paper's `V` (eq. 19), re-derived from (27) for both
//! uncertainty classes, with a weighted Young inequality, and the search for the
//! `(α, β, γ, ε)` that maximise the guaranteed rate.
//!
//! # Derivation, equation by equation
//!
//! Per segment `i` write `a_i = EI*_i + c*_iK1` (closed-loop stiffness), `d_i = b_i + c*_iK2`
//! (closed-loop damping). Substituting (12) with `Δτ = −K1e − K2ė` into (26) gives (27),
//! which the paper has right:
//!
//! ```text
//! (27)  V̇_i = −γ a_i|e_i|² − (β d_i − γI_p,i)|ė_i|² + C_i e_iᵀė_i + (2/l_i)(βė_i + γe_i)ᵀΔh_i,
//!       C_i = α − bγ − βEI* − c*K1β − c*K2γ = α − β a_i − γ d_i.
//! ```
//!
//! **Uncertainty term.** Summed over segments, with `l_min = min_i l_i` and stacked norms,
//! `Σ_i (2/l_i)(βė_i + γe_i)ᵀΔh_i ≤ (2/l_min)(β‖ė‖ + γ‖e‖)‖Δh‖` (Cauchy–Schwarz). Then
//!
//! - `Both` (`‖Δh‖ ≤ η1‖e‖` and `‖Δh‖ ≤ η2‖ė‖`): use the η2 bound on the `β` term and the
//!   η1 bound on the `γ` term: `≤ (2/l_min)(βη2‖ė‖² + γη1‖e‖²)`; no cross term.
//! - `Sum` (`‖Δh‖ ≤ η1‖e‖ + η2‖ė‖`): `(β‖ė‖ + γ‖e‖)(η1‖e‖ + η2‖ė‖)
//!   = γη1‖e‖² + βη2‖ė‖² + (βη1 + γη2)‖e‖‖ė‖`: the same diagonal terms plus the **cross
//!   term** `S‖e‖‖ė‖`, `S = (2/l_min)(βη1 + γη2)`.
//!
//! **Cross terms.** `C_i e_iᵀė_i ≤ |C_i||e_i||ė_i|` — the absolute value the printed (29)–(30)
//! drop — and Young's inequality with weight `ε > 0`, `ab ≤ εa² + b²/(4ε)` (the paper's (20)
//! is `ε = 1/4`), on both `|C_i||e_i||ė_i|` and `S‖e‖‖ė‖`:
//!
//! ```text
//! (28') V̇ ≤ −δ1‖e‖² − δ2‖ė‖²,
//! (29') δ1 = min_i [γ a_i − ε|C_i|] − 2γη1/l_min − εS,
//! (30') δ2 = min_i [β d_i − γI_p,i − |C_i|/(4ε)] − 2βη2/l_min − S/(4ε),
//! ```
//!
//! with `S = 0` for `Both`. With `ε = 1/4`, one segment and `Both` these are [theory §4](crate::theory#4-the-lyapunov-argument)'s
//! `δ1 = γ(EI* + c*K1) − 2γη1/l − |C|/4`, `δ2 = β(b + c*K2) − γI_p − 2βη2/l − |C|`.
//!
//! **Envelope.** (21)–(22) hold per segment (Young with the paper's split), so (18) per
//! segment gives `V ≻ 0`, and `V ≤ ½M*‖x‖²` with `M* = max_i max(α + γI_p,i/2,
//! I_p,i(β + 2γ))` (25). With `m* = min(δ1, δ2) > 0`, `V̇ ≤ −m*‖x‖² ≤ −(2m*/M*)V`, so
//! `rate = 2m*/M*` — twice the exponent of (34), which is also valid but not sharp.
//!
//! # Search
//!
//! For fixed `ε` and a target `ρ = m*/M*` every condition is a homogeneous linear
//! inequality in `(α, β, γ)` (`|C_i|` splits into `±C_i`, `M*` into its branches), so
//! feasibility is a small LP ([`lp::max_min_slack`](super::lp::max_min_slack)) and the best
//! `ρ` is found by bisection (the problem is quasi-linear). `ε` is searched on a log grid
//! with golden-section refinement; `ε = 1/4` is always tried.

use crate::model::{UncertaintyBound, UncertaintyClass};
use crate::stability::lp::max_min_slack;
use crate::stability::printed::row;
use crate::stability::{Certificate, Certifier, Failure, Method, PaperParameters, SegmentLoop, Slack, golden_section};

/// `δ1`, `δ2` of one segment for a fixed sign `s` of `C_i` (`|C_i| ≥ s·C_i`, equality for
/// the right sign), so that they are linear in `x`.
struct Deltas {
    d1: f64,
    d2: f64,
}

impl Certifier {
    fn cross_sum(&self, x: [f64; 3]) -> f64 {
        let [_, beta, gamma] = x;
        // A per-component class enters through the stacked class it implies.
        match self.bound.stacked().class() {
            UncertaintyClass::Both | UncertaintyClass::ComponentBoth => 0.0,
            UncertaintyClass::Sum | UncertaintyClass::ComponentSum => {
                2.0 / self.min_length() * (beta * self.bound.eta1() + gamma * self.bound.eta2())
            }
        }
    }

    fn deltas(&self, s: &SegmentLoop, x: [f64; 3], eps: f64, c_abs: f64) -> Deltas {
        let [_, beta, gamma] = x;
        let lm = self.min_length();
        let (eta1, eta2) = if self.bound.is_zero() { (0.0, 0.0) } else { (self.bound.eta1(), self.bound.eta2()) };
        let cross = c_abs + self.cross_sum(x);
        Deltas {
            d1: gamma * s.stiff() - 2.0 * gamma * eta1 / lm - eps * cross,
            d2: beta * s.damp() - gamma * s.ip - 2.0 * beta * eta2 / lm - cross / (4.0 * eps),
        }
    }

    fn ip_max(&self) -> f64 {
        self.loops().map(|(_, s)| s.ip).fold(0.0, f64::max)
    }

    /// The corrected conditions (29′), (30′), (18) at given `(α, β, γ, ε)` (see the
    /// `corrected` module docs for the derivation), with slacks. `certified` when all hold
    /// strictly; then `rate = 2m*/M*` (the sharper envelope, [theory §4](crate::theory#4-the-lyapunov-argument)).
    pub fn corrected_at(&self, params: PaperParameters) -> Certificate {
        let x = [params.alpha, params.beta, params.gamma];
        let mut cert = self.blank(Method::Corrected);
        let (mut holds, mut m_star, mut big_m) = (true, f64::INFINITY, 0.0f64);
        let mut ps = Vec::new();
        for (i, s) in self.loops() {
            let c = params.alpha - params.beta * s.stiff() - params.gamma * s.damp();
            let d = self.deltas(&s, x, params.epsilon, c.abs());
            let s18a = params.alpha - 0.5 * params.gamma * s.ip;
            let s18b = params.beta - 2.0 * params.gamma;
            for (name, v) in [
                ("delta1 (29') seg", d.d1),
                ("delta2 (30') seg", d.d2),
                ("(18a) alpha > gamma I_p/2 seg", s18a),
                ("(18b) beta > 2 gamma seg", s18b),
            ] {
                holds &= v > 0.0;
                cert.slacks.push(Slack { name: format!("{name} {i}"), value: v });
            }
            m_star = m_star.min(d.d1.min(d.d2));
            big_m =
                big_m.max((params.alpha + 0.5 * params.gamma * s.ip).max(s.ip * (params.beta + 2.0 * params.gamma)));
            ps.push(params.lyapunov_matrix(s.ip));
        }
        if let Some(f) = self.nominal_failure() {
            holds = false;
            cert.failure = Some(f);
        } else if !holds {
            cert.failure = Some(Failure::ConditionsViolated);
        }
        cert.certified = holds;
        cert.rate = if holds { 2.0 * m_star / big_m } else { 0.0 };
        cert.lyapunov = self.spread(&ps);
        cert.paper = Some(params);
        cert
    }

    /// LP rows for `min(δ1, δ2) ≥ ρ·M*` (and (18), `γ > 0`) at Young weight `eps`.
    fn corrected_rows(&self, eps: f64, rho: f64) -> Vec<[f64; 3]> {
        let ip = self.ip_max();
        let m_rows = [row(|x| x[0] + 0.5 * x[2] * ip), row(|x| ip * (x[1] + 2.0 * x[2]))];
        let mut rows = vec![[0.0, 0.0, 1.0], row(|x| x[0] - 0.5 * x[2] * ip), row(|x| x[1] - 2.0 * x[2])];
        for (_, s) in self.loops() {
            for sign in [1.0, -1.0] {
                let c = |x: [f64; 3]| sign * (x[0] - x[1] * s.stiff() - x[2] * s.damp());
                let d1 = row(|x| self.deltas(&s, x, eps, c(x)).d1);
                let d2 = row(|x| self.deltas(&s, x, eps, c(x)).d2);
                for d in [d1, d2] {
                    for m in &m_rows {
                        rows.push([d[0] - rho * m[0], d[1] - rho * m[1], d[2] - rho * m[2]]);
                    }
                }
            }
        }
        rows
    }

    /// Largest `ρ = m*/M*` at Young weight `eps` and its witness, if `ρ > 0` is feasible.
    fn corrected_best_at(&self, eps: f64) -> Option<(f64, [f64; 3])> {
        let feasible = |rho: f64| max_min_slack(&self.corrected_rows(eps, rho), &[]).filter(|o| o.t > 0.0);
        let mut best = feasible(0.0)?;
        let (mut lo, mut hi) = (0.0, 1.0);
        let mut k = 0;
        while let Some(o) = feasible(hi) {
            (lo, best) = (hi, o);
            hi *= 4.0;
            k += 1;
            if k > 40 {
                break;
            }
        }
        for _ in 0..48 {
            let mid = 0.5 * (lo + hi);
            match feasible(mid) {
                Some(o) => (lo, best) = (mid, o),
                None => hi = mid,
            }
            if hi - lo <= 1e-8 * hi {
                break;
            }
        }
        Some((lo, best.x))
    }

    /// The best corrected certificate for a fixed Young weight `ε` (the paper's split is
    /// `ε = 1/4`): bisection over LPs in `(α, β, γ)` only.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `epsilon` is finite and > 0.
    pub fn corrected_with_epsilon(&self, epsilon: f64) -> crate::Result<Certificate> {
        crate::error::require_positive("epsilon", epsilon)?;
        if let Some(f) = self.nominal_failure() {
            let mut cert = self.blank(Method::Corrected);
            cert.failure = Some(f);
            return Ok(cert);
        }
        Ok(self.corrected_from(epsilon, self.corrected_best_at(epsilon)))
    }

    fn corrected_from(&self, eps: f64, found: Option<(f64, [f64; 3])>) -> Certificate {
        let Some((_, x)) = found else {
            let mut cert = self.blank(Method::Corrected);
            cert.failure = Some(Failure::UncertaintyTooLarge { max_eta_scale: None });
            return cert;
        };
        match PaperParameters::with_epsilon(x[0] / x[2], x[1] / x[2], 1.0, eps) {
            Ok(p) => self.corrected_at(p),
            Err(_) => {
                let mut cert = self.blank(Method::Corrected);
                cert.failure = Some(Failure::ConditionsViolated);
                cert
            }
        }
    }

    /// Finds the `(α, β, γ, ε)` maximising the corrected guaranteed rate (see the
    /// `corrected` module docs) and returns [`Certifier::corrected_at`] of them. Not
    /// certified (with the reason) when no positive rate is feasible.
    pub fn corrected(&self) -> Certificate {
        if let Some(f) = self.nominal_failure() {
            let mut cert = self.blank(Method::Corrected);
            cert.failure = Some(f);
            return cert;
        }
        // Score an ε by the rate its witness actually certifies (re-evaluated exactly), so
        // rounding in the witness cannot make a tie look like a win.
        let score = |log_eps: f64| {
            let eps = 10f64.powf(log_eps);
            let c = self.corrected_from(eps, self.corrected_best_at(eps));
            if c.certified { c.rate } else { -1.0 }
        };
        let wins = |v: f64, best: f64| v > best + 1e-9 * best.abs();
        let mut best = (0.25f64.log10(), score(0.25f64.log10()));
        let (lo, hi, n) = (-4.0, 4.0, 13);
        let step = (hi - lo) / (n - 1) as f64;
        for k in 0..n {
            let le = lo + k as f64 * step;
            let v = score(le);
            if wins(v, best.1) {
                best = (le, v);
            }
        }
        // Golden section around the best grid point.
        let probes = golden_section(best.0 - step, best.0 + step, 16, |p, q| p > q, score);
        for (x, v) in probes {
            if wins(v, best.1) {
                best = (x, v);
            }
        }
        let eps = 10f64.powf(best.0);
        let mut cert = self.corrected_from(eps, self.corrected_best_at(eps).filter(|_| best.1 >= 0.0));
        if let Some(Failure::UncertaintyTooLarge { max_eta_scale }) = &mut cert.failure {
            let s = self.corrected_max_scale();
            *max_eta_scale = Some(s);
            cert.margin = s;
        }
        if cert.certified {
            if let Some(p) = cert.paper {
                cert.margin = self.witness_scale(p);
            }
        }
        cert
    }

    /// The largest `s` such that the witness `p` itself satisfies (29′)–(30′) with
    /// `(sη1, sη2)`: every η term enters `δ1`, `δ2` linearly with a negative sign, so each
    /// condition is `δ(s) = δ(0) − s·(δ(0) − δ(1))` and the supremum is `min δ(0)/(δ(0) − δ(1))`
    /// over the conditions whose `δ` falls (`+∞` when none does: a zero bound). A lower
    /// bound on the corrected check's margin (another witness may survive more).
    fn witness_scale(&self, p: PaperParameters) -> f64 {
        let x = [p.alpha, p.beta, p.gamma];
        let zero = self.rebound(UncertaintyBound::zero());
        let mut scale = f64::INFINITY;
        for (_, s) in self.loops() {
            let c = (p.alpha - p.beta * s.stiff() - p.gamma * s.damp()).abs();
            let (d0, d1) = (zero.deltas(&s, x, p.epsilon, c), self.deltas(&s, x, p.epsilon, c));
            for (a, b) in [(d0.d1, d1.d1), (d0.d2, d1.d2)] {
                let fall = a - b;
                if fall > 0.0 {
                    scale = scale.min(a / fall);
                }
            }
        }
        scale.max(0.0)
    }

    /// The largest `s ≤ 1` (bisection) such that [`Certifier::corrected`] certifies
    /// `(sη1, sη2)`.
    ///
    /// Each candidate `s` is accepted only if the LP witness for some `ε` of the
    /// `corrected()` grid (`ε = 1/4` and 13 points on `10^[-4, 4]`), **re-evaluated exactly**
    /// with [`Certifier::corrected_at`], certifies. The LP's `t > 0` alone is not enough:
    /// its feasibility tolerance scales with the largest row entry, so for large η (rows
    /// ~ 1e6) it admits infeasible points, and would report a scale of ≈ 1 where only
    /// ≈ 1e-6 certifies. Feasibility is monotone in `s` (every η term enters (29′)–(30′)
    /// with a negative sign); the bracket is found geometrically (factors of 4 down from 1)
    /// and refined by bisection to about 1e-9 relative, and `lo` only ever moves to points
    /// that passed, so the returned scale itself certifies.
    fn corrected_max_scale(&self) -> f64 {
        // The same points `corrected()` evaluates first (same arithmetic), so a scale accepted
        // here is one `corrected()` certifies.
        let (lo, hi, n) = (-4.0, 4.0, 13);
        let step = (hi - lo) / (n - 1) as f64;
        let grid: Vec<f64> = std::iter::once(0.25f64.log10()).chain((0..n).map(|k| lo + k as f64 * step)).collect();
        let feasible = |s: f64| {
            let Ok(b) = UncertaintyBound::new(self.bound.class(), s * self.bound.eta1(), s * self.bound.eta2()) else {
                return false;
            };
            let c = self.rebound(b);
            grid.iter().any(|&le| {
                let eps = 10f64.powf(le);
                c.corrected_from(eps, c.corrected_best_at(eps)).certified
            })
        };
        if !feasible(0.0) {
            return 0.0;
        }
        // Bracket geometrically first (the boundary can be ~1e-10 for large η, below the
        // absolute resolution of a bisection on [0, 1]), then bisect to 1e-9 relative.
        let mut hi = 1.0;
        let mut lo = 0.25;
        while !feasible(lo) {
            hi = lo;
            lo *= 0.25;
            if lo < 1e-300 {
                return 0.0;
            }
        }
        for _ in 0..32 {
            let mid = 0.5 * (lo + hi);
            if feasible(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}
