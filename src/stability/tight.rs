//! The tight certificate ([theory §5](crate::theory#5-the-tight-certificate)): a general quadratic `V = Σ_k x_kᵀ P_i x_k` per
//! component, found with the S-procedure and the KYP lemma, then verified directly.
//!
//! # Derivation
//!
//! Per component, `ẋ = A x + B w`, `A = [[0, 1], [−a0, −a1]]`, `a0 = (EI* + c*K1)/I_p`,
//! `a1 = (b + c*K2)/I_p`, `B = (0, 2/(l I_p))`, `w = Δh` (eq. 12). For `V̇ ≤ −2σV` write
//! `Ā = A + σI`; then `V̇ + 2σV = Σ_k 2x_kᵀP(Ā x_k + B w_k)`. The class constraints are sums
//! over components of quadratic forms:
//!
//! - `Both`: `η1²‖e‖² − ‖w‖² ≥ 0` and `η2²‖ė‖² − ‖w‖² ≥ 0`; multipliers `θ, 1 − θ ≥ 0`
//!   (normalised so the `‖w‖²` weight is 1; the absolute scale is absorbed by `P`);
//! - `Sum`: `(η1‖e‖ + η2‖ė‖)² ≤ (1+ρ)η1²‖e‖² + (1+1/ρ)η2²‖ė‖²` (Young, any `ρ > 0`), one
//!   multiplier.
//!
//! Adding them (S-procedure) gives `V̇ + 2σV ≤ Σ_k [x_k; w_k]ᵀ M [x_k; w_k]` with
//!
//! ```text
//! M = [[PĀ + ĀᵀP + Q, PB], [BᵀP, −1]],   Q = diag(q1, q2) = EᵀE,
//! Both: Q = diag(θη1², (1−θ)η2²)        Sum: Q = diag((1+ρ)η1², (1+1/ρ)η2²).
//! ```
//!
//! `M ⪯ 0` per component suffices for the stacked arm (it is a sum over components, so the
//! adversary may put its whole budget on one component and still cannot win). By the KYP
//! lemma a `P` with `M ≺ 0` exists iff `Ā` is Hurwitz and `‖E(sI − Ā)⁻¹B‖∞ < 1`
//! ([`component_peak`], closed form). So: bisection on `σ`, a 1-D search on the
//! multiplier (the feasible multipliers at fixed `σ` form an interval, so `σ*` is
//! quasi-concave in it: coarse grid, then golden section), `P` from the Hamiltonian's stable
//! subspace ([`component_riccati`]) at a slightly smaller `σ` with `Q` slightly
//! inflated (so `P ≻ 0` and `M ≺ 0` strictly), or from a plain Lyapunov solve when the
//! bound is zero or tiny, and finally the direct, scale-invariant check with the true `Q`:
//! the rate returned is the one `P` itself certifies, `−½ λmax(P^{-1/2} N₀ P^{-1/2})`
//! (`N₀` the Schur complement of `M` at `σ = 0`) minus a rounding allowance, never a
//! tolerance on `λmax(M)`, whose size depends on the arbitrary scale of `P`.
//!
//! Different segments get their own `P_i`, but share `σ` and the multiplier (the
//! constraints are on the stacked norms). So does each component of a segment whose θ and q
//! gains differ: it is one more loop with its own `A` and its own `P` (see [`Certifier`]).
//! The reported rate is the worst loop's.

use crate::error::Result;
use crate::model::{UncertaintyBound, UncertaintyClass};
use crate::stability::hinf::{component_peak, component_riccati, sym2_eigenvalues};
use crate::stability::{Certificate, Certifier, Failure, Method, Multiplier, SegmentLoop, Slack, golden_section};

/// Name of the slack that carries segment `i`'s margin over the certified rate, as
/// `"{RATE_SLACK} {i}"` (read back by [`Certificate::limiting_segment`]).
pub(crate) const RATE_SLACK: &str = "-lambda_max(P^-1/2 N P^-1/2) seg";

/// Grid points of the multiplier search before golden-section refinement.
const GRID: usize = 17;
/// Bisection steps on σ.
const BISECT: usize = 52;
/// Golden-section steps of the per-segment scale search in [`certified_sigma`].
const SCALE_STEPS: usize = 60;

/// How the multiplier parameter `m ∈ [0, 1]` maps to the weights `(q1, q2)`.
///
/// The weights are kept **normalised**: `s = max(η1, η2)` and `e_j = (η_j/s)² ≤ 1`, so the
/// true weights are `s²·q(m)` and the true peak is `s·peak(q(m))` (the H∞ norm is
/// homogeneous in `E`). Squaring the raw η's overflows for `η ≳ 1e154` (and `0·∞ = NaN`)
/// and underflows for `η ≲ 1e-154`; the normalised form keeps every η finite and exact.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Weights {
    class: UncertaintyClass,
    e1: f64,
    e2: f64,
    pub(crate) s: f64,
}

impl Weights {
    /// The weights of `bound`'s stacked class (a per-component class through the stacked
    /// class it implies, [`UncertaintyBound::stacked`]).
    pub(crate) fn new(bound: &UncertaintyBound) -> Self {
        let bound = &bound.stacked();
        let s = bound.eta1().max(bound.eta2());
        if bound.is_zero() || !(s > 0.0) {
            return Weights { class: bound.class(), e1: 0.0, e2: 0.0, s: 0.0 };
        }
        Weights { class: bound.class(), e1: (bound.eta1() / s).powi(2), e2: (bound.eta2() / s).powi(2), s }
    }

    /// Range of `m` searched, or `None` when a single value is optimal.
    pub(crate) fn range(&self) -> Option<(f64, f64)> {
        match self.class {
            _ if self.e1 == 0.0 && self.e2 == 0.0 => None,
            UncertaintyClass::Both => Some((0.0, 1.0)),
            UncertaintyClass::Sum if self.e1 == 0.0 || self.e2 == 0.0 => None,
            _ => Some((1e-9, 1.0 - 1e-9)),
        }
    }

    /// The single optimal `m` when [`Weights::range`] is `None`.
    pub(crate) fn fixed(&self) -> f64 {
        if self.e1 == 0.0 { 0.0 } else { 1.0 }
    }

    /// Normalised `(q1, q2)` (true weights `s²·q`). Both: `θ = m`. Sum: `t = m = 1/(1+ρ)`,
    /// `q = (η1²/t, η2²/(1−t))`.
    pub(crate) fn q(&self, m: f64) -> (f64, f64) {
        match self.class {
            UncertaintyClass::Both => (m * self.e1, (1.0 - m) * self.e2),
            _ => {
                let q1 = if self.e1 == 0.0 { 0.0 } else { self.e1 / m };
                let q2 = if self.e2 == 0.0 { 0.0 } else { self.e2 / (1.0 - m) };
                (q1, q2)
            }
        }
    }

    /// The parameter `m` of a certificate's multiplier (the inverse of
    /// [`Weights::multiplier`]); [`Weights::fixed`] when there is none.
    pub(crate) fn parameter(&self, multiplier: Option<Multiplier>) -> f64 {
        match (self.range(), multiplier) {
            (None, _) | (_, None) => self.fixed(),
            (Some(_), Some(Multiplier::Theta(t))) => t,
            (Some((lo, hi)), Some(Multiplier::Rho(rho))) => (1.0 / (1.0 + rho)).clamp(lo, hi),
        }
    }

    pub(crate) fn multiplier(&self, m: f64) -> Option<Multiplier> {
        if self.e1 == 0.0 && self.e2 == 0.0 {
            return None;
        }
        Some(match self.class {
            UncertaintyClass::Both => Multiplier::Theta(m),
            UncertaintyClass::Sum if m <= 0.0 => Multiplier::Rho(f64::MAX),
            _ => Multiplier::Rho((1.0 - m) / m),
        })
    }
}

/// The largest true peak `s·max_i ‖E_q G_i‖∞` over the segments. A NaN peak (overflow in
/// a weight, a non-finite plant coefficient) counts as `+∞`: infeasible, never dropped.
fn peak_all(loops: &[SegmentLoop], w: &Weights, q: (f64, f64), sigma: f64) -> f64 {
    let mut worst = 0.0f64;
    for s in loops {
        let p = component_peak(s.a0(), s.a1(), s.b2(), q.0, q.1, sigma) * w.s;
        if p.is_nan() {
            return f64::INFINITY;
        }
        worst = worst.max(p);
    }
    worst
}

/// Largest σ with all peaks `< 1`; if even `σ = 0` fails, `1 − peak(σ = 0) ≤ 0`, so that
/// the function stays unimodal in the multiplier (the peak at σ = 0 is convex in it and
/// smallest inside the feasible interval) and the search walks towards feasibility instead
/// of facing a flat plateau.
fn best_sigma(loops: &[SegmentLoop], w: &Weights, q: (f64, f64)) -> f64 {
    let p0 = peak_all(loops, w, q, 0.0);
    if !(p0 < 1.0) {
        return if p0.is_finite() { 1.0 - p0 } else { f64::MIN };
    }
    let mut lo = 0.0;
    let mut hi = loops.iter().map(SegmentLoop::slowest_decay).fold(f64::INFINITY, f64::min);
    for _ in 0..BISECT {
        let mid = 0.5 * (lo + hi);
        if peak_all(loops, w, q, mid) < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Maximises (`maximise = true`) or minimises a unimodal `f` on `[lo, hi]`: grid, then
/// golden section around the best grid point. Returns `(argbest, best)`.
pub(crate) fn search_1d(lo: f64, hi: f64, maximise: bool, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let better = |a: f64, b: f64| if maximise { a > b } else { a < b };
    let step = (hi - lo) / (GRID - 1) as f64;
    let mut best = (lo, f(lo));
    for k in 1..GRID {
        let m = if k + 1 == GRID { hi } else { lo + k as f64 * step };
        let v = f(m);
        if better(v, best.1) {
            best = (m, v);
        }
    }
    let (a, b) = ((best.0 - step).max(lo), (best.0 + step).min(hi));
    // 0.618^34 ≈ 8e-8 of the bracket: far below what the rate tolerance needs.
    for (x, v) in golden_section(a, b, 34, better, &f) {
        if better(v, best.1) {
            best = (x, v);
        }
    }
    best
}

pub(crate) type Mat2 = [[f64; 2]; 2];

/// The generalized eigenvalue `λmax(P^{-1/2} N P^{-1/2})` for symmetric `N`
/// and `P ≻ 0` (Cholesky `P = LLᵀ`), or `None` when `P` is not safely positive definite
/// (`λmin/λmax ≤ 1e-12`: too ill-conditioned for the rounding allowance below to hold).
/// Also returns `cond(P)` and `λmin(P)`.
pub(super) fn relative_max_eigenvalue(n: &Mat2, p: &Mat2) -> Option<(f64, f64, f64)> {
    let l11 = p[0][0].sqrt();
    if !(l11 > 0.0 && l11.is_finite()) {
        return None;
    }
    let l21 = p[0][1] / l11;
    let d = p[1][1] - l21 * l21;
    if !(d > 0.0) {
        return None;
    }
    let l22 = d.sqrt();
    let (_, pmax) = sym2_eigenvalues(p);
    let pmin = (l11 * l22).powi(2) / pmax;
    if !(pmin > 1e-12 * pmax && pmax.is_finite()) {
        return None;
    }
    // M = L⁻¹ N L⁻ᵀ, with L⁻¹ = [[1/l11, 0], [−l21/(l11 l22), 1/l22]].
    let li = [[1.0 / l11, 0.0], [-l21 / (l11 * l22), 1.0 / l22]];
    let mut ln = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            ln[i][j] = li[i][0] * n[0][j] + li[i][1] * n[1][j];
        }
    }
    let mut m = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            m[i][j] = ln[i][0] * li[j][0] + ln[i][1] * li[j][1];
        }
    }
    let mu = sym2_eigenvalues(&m).1;
    mu.is_finite().then_some((mu, pmax / pmin, pmin))
}

/// The decay `σ` that `V = x_kᵀ (t·P̃) x_k` certifies for one segment, **exactly** in the
/// sense of [`Certifier::tight`]'s docs, and the best scale `u` (`t = s·u`).
///
/// With `N(σ) = P Ā + ĀᵀP + Q + PBBᵀP` (the Schur complement of the S-procedure matrix
/// `M`, so `M ⪯ 0 ⟺ N ⪯ 0`), true `Q = s²q`, `P = s·u·P̃`:
/// `N(σ)/(s·u) = N₀ + 2σP̃` with `N₀ = P̃A + AᵀP̃ + s(q/u + u P̃BBᵀP̃)`. `N` is affine in `σ`,
/// so the largest certified `σ` is `−λmax(P̃^{-1/2} N₀ P̃^{-1/2})/2`: scale-invariant in `P̃`,
/// no tolerance. A rounding allowance (a generous multiple of the unit roundoff times the
/// magnitudes that enter `N₀`, relative to `λmin(P̃)`) is subtracted so the result is on the
/// safe side of floating point. `u` is chosen by golden section on `ln u` (`λmax` of a
/// matrix convex in `u` is convex, so `σ(u)` is unimodal). For `q = 0` the constraints force
/// `w ≡ 0` (a zero bound, or `Both` with a zero constant) and the `B` term is dropped: a
/// plain Lyapunov inequality.
///
/// `vertices` lists the `(a0, a1)` of `A = [[0, 1], [−a0, −a1]]` that must all be
/// certified by the same `P` and the same S-procedure multiplier: one for the plain loop,
/// the vertices of a polytopic linear differential inclusion for a saturated one (`N` is
/// affine in `A`, so the vertices certify the whole polytope). The result is the worst
/// vertex's `σ` at the `u` best for that worst case (`min` of functions concave in `u` is
/// concave, so still unimodal).
pub(crate) fn certified_sigma(p: &Mat2, vertices: &[(f64, f64)], b2: f64, s: f64, q: (f64, f64)) -> (f64, f64) {
    let Some((top, eval)) = sigma_at_scale(p, vertices, b2, s, q) else { return (f64::NEG_INFINITY, 1.0) };
    let pn = p.map(|r| r.map(|v| v / top));
    let pb = [pn[0][1] * b2, pn[1][1] * b2];
    if s == 0.0 || (q.0 == 0.0 && q.1 == 0.0) {
        return (eval(1.0), 1.0);
    }
    let pbb = pb[0] * pb[0] + pb[1] * pb[1];
    let qn = q.0.max(q.1);
    let u0 = if pbb > 0.0 { (qn / pbb).sqrt() } else { 1.0 };
    if !(u0 > 0.0 && u0.is_finite()) {
        return (f64::NEG_INFINITY, 1.0);
    }
    let (lo, hi) = (u0.ln() - 35.0, u0.ln() + 35.0);
    let (lu, best) = search_scale(lo, hi, |x| eval(x.exp()));
    (best, lu.exp() / top)
}

/// The `σ` that `P` certifies **at its own scale**, with the S-procedure multiplier fixed at
/// 1 (the normalisation of the stored matrices: `P = s·u·P̃`, so `u = λmax(P)/s`). This is
/// the check of a returned certificate, in which the segments' relative scales matter (they
/// share one multiplier). For `q = 0` or `s = 0` the scale is irrelevant.
pub(crate) fn sigma_at_unit_multiplier(p: &Mat2, vertices: &[(f64, f64)], b2: f64, s: f64, q: (f64, f64)) -> f64 {
    let Some((top, eval)) = sigma_at_scale(p, vertices, b2, s, q) else { return f64::NEG_INFINITY };
    if s == 0.0 || (q.0 == 0.0 && q.1 == 0.0) { eval(1.0) } else { eval(top / s) }
}

/// `λmax(P)` and `u ↦ σ(u)` for `P̃ = P/λmax(P)` (see [`certified_sigma`]); `None` when `P`
/// has no positive eigenvalue or there is no vertex.
fn sigma_at_scale(
    p: &Mat2,
    vertices: &[(f64, f64)],
    b2: f64,
    s: f64,
    q: (f64, f64),
) -> Option<(f64, impl Fn(f64) -> f64)> {
    let (_, top) = sym2_eigenvalues(p);
    if !(top > 0.0 && top.is_finite()) || vertices.is_empty() {
        return None;
    }
    let p = p.map(|r| r.map(|v| v / top));
    let pb = [p[0][1] * b2, p[1][1] * b2];
    let lyapunov_parts = |&(a0, a1): &(f64, f64)| {
        let a = [[0.0, 1.0], [-a0, -a1]];
        let mut g0 = [[0.0; 2]; 2];
        let mut mag = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                let (x, y) = (p[i][0] * a[0][j] + p[i][1] * a[1][j], a[0][i] * p[0][j] + a[1][i] * p[1][j]);
                g0[i][j] = x + y;
                mag[i][j] = (p[i][0] * a[0][j]).abs()
                    + (p[i][1] * a[1][j]).abs()
                    + (a[0][i] * p[0][j]).abs()
                    + (a[1][i] * p[1][j]).abs();
            }
        }
        (g0, mag)
    };
    let parts: Vec<(Mat2, Mat2)> = vertices.iter().map(lyapunov_parts).collect();
    let w_zero = s == 0.0 || (q.0 == 0.0 && q.1 == 0.0);
    let eval = move |u: f64| -> f64 {
        let mut worst = f64::INFINITY;
        for (g0, mag) in &parts {
            let (mut n, mut m) = (*g0, *mag);
            if !w_zero {
                for i in 0..2 {
                    for j in 0..2 {
                        let qd = if i == j { [q.0, q.1][i] / u } else { 0.0 };
                        let t = s * (qd + u * pb[i] * pb[j]);
                        n[i][j] += t;
                        m[i][j] += t.abs();
                    }
                }
            }
            let Some((mu, cond, pmin)) = relative_max_eigenvalue(&n, &p) else { return f64::NEG_INFINITY };
            let norm = m.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
            let err = 64.0 * f64::EPSILON * (norm / pmin + mu.abs() * cond);
            let sigma = -0.5 * (mu + err);
            if sigma.is_nan() {
                return f64::NEG_INFINITY;
            }
            worst = worst.min(sigma);
        }
        worst
    };
    Some((top, eval))
}

/// Golden-section maximisation of a unimodal `f` on `[lo, hi]`; `(argmax, max)`.
fn search_scale(lo: f64, hi: f64, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let [(x1, f1), (x2, f2)] = golden_section(lo, hi, SCALE_STEPS, |p, q| p > q, f);
    if f1 > f2 { (x1, f1) } else { (x2, f2) }
}

/// `L` with `LĀ + ĀᵀL = −I` (`Ā = A + σI`, Hurwitz): the Lyapunov candidate for `P̃`,
/// exact for a zero bound and near-optimal for tiny ones, where the Riccati solve from the
/// Hamiltonian is dominated by rounding (its off-diagonal blocks vanish).
pub(crate) fn lyapunov_candidate(a0: f64, a1: f64, sigma: f64) -> Option<Mat2> {
    // Ā = [[a, b], [c, d]], L = [[x, y], [y, z]]:
    // 2(a x + c y) = −1,  b x + (a + d) y + c z = 0,  2(b y + d z) = −1.
    let (a, b, c, d) = (sigma, 1.0, -a0, sigma - a1);
    let m = nalgebra::Matrix3::new(2.0 * a, 2.0 * c, 0.0, b, a + d, c, 0.0, 2.0 * b, 2.0 * d);
    let x = m.lu().solve(&nalgebra::Vector3::new(-1.0, 0.0, -1.0))?;
    let l = [[x[0], x[1]], [x[1], x[2]]];
    l.iter().flatten().all(|v| v.is_finite()).then_some(l)
}

impl Certifier {
    /// The tight certificate ([theory §5](crate::theory#5-the-tight-certificate); see the `tight` module docs for the derivation):
    /// the largest `σ` such that `V = Σ x_kᵀ P_i x_k` decays as `V̇ ≤ −2σV` under every
    /// admissible `Δh`, the multiplier, and `P_i` per segment, verified directly before it
    /// is returned. `rate = 2σ`.
    ///
    /// # Verification
    ///
    /// The returned rate is the one the returned `P_i` **provably** give, computed from
    /// them, not the bisection's `σ`: per segment, `σ_i = −½ λmax(P^{-1/2} N₀ P^{-1/2})`
    /// minus a rounding allowance, where `N₀` is the Schur complement of the S-procedure
    /// matrix at `σ = 0` (it is affine in `σ`). This is invariant under scaling `P`, so a
    /// `P` that is tiny (a zero or tiny bound, or a segment much better damped than the
    /// worst one) cannot pass on an absolute tolerance; a test such as
    /// `λmax(M) ≤ 1e-10·scale` would accept a `P ~ 1e-14` whose `V` grows. Candidates per
    /// segment: the Riccati solution with weights inflated relative to **that** segment's
    /// own peak, and the Lyapunov solution `LĀ + ĀᵀL = −I`; each is rescaled optimally and
    /// the best kept. The rate reported is `min_i σ_i`, capped at the backed-off bisection
    /// `σ` (`σ*·(1 − 10⁻⁴)` normally, larger back-offs only when that does not verify).
    ///
    /// `margin` is [`Certifier::max_uncertainty_scale`] (0 for a nominally unstable loop).
    ///
    /// When no certificate exists, `failure` says why: a nominally unstable segment, or an
    /// uncertainty too large, with the largest scale `s` such that `(sη1, sη2)` would still
    /// certify (`s = 1/min_mult max_i ‖E G_i‖∞` at `σ = 0`, finite for every finite η:
    /// the weights are normalised by `max(η1, η2)` so `η²` never overflows).
    ///
    /// # Errors
    /// None: when no candidate verifies (should not happen), the result is
    /// [`Failure::VerificationFailed`] inside an uncertified certificate, carrying the
    /// largest relative eigenvalue `−2σ_i` found. The `Result` leaves room for a solver that
    /// can fail to converge ([`Error::NoConvergence`](crate::Error::NoConvergence)).
    pub fn tight(&self) -> Result<Certificate> {
        let mut cert = self.tight_search()?;
        cert.margin = self.max_uncertainty_scale().unwrap_or(0.0);
        Ok(cert)
    }

    /// [`Certifier::tight`] without the margin.
    fn tight_search(&self) -> Result<Certificate> {
        if self.bound.class().is_componentwise() && !self.bound.is_zero() {
            return self.tight_componentwise();
        }
        let mut cert = self.blank(Method::Tight);
        if let Some(f) = self.nominal_failure() {
            cert.failure = Some(f);
            return Ok(cert);
        }
        let loops: Vec<SegmentLoop> = self.loops().map(|(_, s)| s).collect();
        let w = Weights::new(&self.bound);
        let (m, sigma) = match w.range() {
            None => (w.fixed(), best_sigma(&loops, &w, w.q(w.fixed()))),
            Some((lo, hi)) => search_1d(lo, hi, true, |m| best_sigma(&loops, &w, w.q(m))),
        };
        if sigma <= 0.0 {
            cert.failure = Some(Failure::UncertaintyTooLarge { max_eta_scale: Some(self.max_eta_scale(&loops, &w)) });
            return Ok(cert);
        }
        let q = w.q(m);
        cert.multiplier = w.multiplier(m);
        let mut best: Option<(f64, Vec<Mat2>, Vec<f64>)> = None;
        for backoff in [1e-4, 1e-3, 1e-2, 1e-1] {
            let sc = sigma * (1.0 - backoff);
            let (rate_sigma, ps, per_seg) = self.verified_matrices(&loops, &w, q, sc);
            if best.as_ref().is_none_or(|b| rate_sigma > b.0) {
                best = Some((rate_sigma, ps, per_seg));
            }
            if rate_sigma >= sc {
                break;
            }
        }
        let Some((rate_sigma, ps, per_seg)) = best else { unreachable!("at least one back-off is tried") };
        if !(rate_sigma > 0.0) {
            cert.failure = Some(Failure::VerificationFailed { max_eigenvalue: -2.0 * rate_sigma });
            return Ok(cert);
        }
        cert.certified = true;
        cert.rate = 2.0 * rate_sigma;
        cert.lyapunov = self.spread(&ps);
        for (g, (s, p)) in loops.iter().zip(&ps).enumerate() {
            let seg = self.distinct[g];
            let (pmin, pmax) = sym2_eigenvalues(p);
            cert.slacks.push(Slack { name: format!("{RATE_SLACK} {seg}"), value: 2.0 * (per_seg[g] - rate_sigma) });
            cert.slacks.push(Slack { name: format!("lambda_min(P)/lambda_max(P) seg {seg}"), value: pmin / pmax });
            let peak = component_peak(s.a0(), s.a1(), s.b2(), q.0, q.1, rate_sigma) * w.s;
            cert.slacks.push(Slack { name: format!("1 - Hinf peak seg {seg}"), value: 1.0 - peak });
        }
        Ok(cert)
    }

    /// Per segment, the best verified candidate `P_i` at the bisection's `sigma` (see
    /// [`Certifier::tight`]): returns `(min(σ_min, sigma), P_i, σ_i)`, `σ_i` being what
    /// each `P_i` certifies exactly (`−∞` when no candidate is positive definite).
    fn verified_matrices(
        &self,
        loops: &[SegmentLoop],
        w: &Weights,
        q: (f64, f64),
        sigma: f64,
    ) -> (f64, Vec<Mat2>, Vec<f64>) {
        let mut ps = Vec::with_capacity(loops.len());
        let mut per_seg = Vec::with_capacity(loops.len());
        for s in loops {
            let (a0, a1, b2) = (s.a0(), s.a1(), s.b2());
            let mut cands: Vec<Mat2> = lyapunov_candidate(a0, a1, sigma).into_iter().collect();
            if w.s > 0.0 && q.0.max(q.1) > 0.0 {
                // Riccati for P̃ = P/s: weights s·q_r and input b2·√s. Regularise relative to
                // this segment's own peak with unit weights, not the worst segment's.
                let unit = component_peak(a0, a1, b2, 1.0, 1.0, sigma) * w.s;
                let base = (q.0.max(q.1)).max(if unit > 0.0 { 0.25 / (unit * unit) } else { 0.0 });
                let bs = b2 * w.s.sqrt();
                for delta in [1e-6, 1e-8, 1e-4] {
                    let qr = (q.0 * (1.0 + delta) + delta * base, q.1 * (1.0 + delta) + delta * base);
                    let pk = component_peak(a0, a1, b2, qr.0, qr.1, sigma) * w.s;
                    if !(pk < 1.0) {
                        continue;
                    }
                    if let Ok(p) = component_riccati(a0, a1, bs, w.s * qr.0, w.s * qr.1, sigma) {
                        cands.push(p);
                    }
                }
            }
            let mut best = (f64::NEG_INFINITY, [[0.0; 2]; 2]);
            for p in &cands {
                let (sg, u) = certified_sigma(p, &[(a0, a1)], b2, w.s, q);
                if sg > best.0 {
                    // Store P = s·u·P̃ (the S-procedure normalisation, `w` weight 1) when
                    // representable; otherwise drop the common factor `s` (it is shared by
                    // all segments, and a common positive factor on V certifies the same rate).
                    let t = if w.s > 0.0 && (w.s * u).is_normal() && (w.s * u) < 1e250 { w.s * u } else { u };
                    let scaled = p.map(|r| r.map(|v| v * t));
                    let scaled = if scaled.iter().flatten().all(|v| v.is_finite()) && sym2_eigenvalues(&scaled).0 > 0.0
                    {
                        scaled
                    } else {
                        p.map(|r| r.map(|v| v * u))
                    };
                    best = (sg, scaled);
                }
            }
            per_seg.push(best.0);
            ps.push(best.1);
        }
        let worst = per_seg.iter().copied().fold(f64::INFINITY, f64::min);
        (worst.min(sigma), ps, per_seg)
    }

    /// `sup s` such that `(sη1, sη2)` certifies: `1 / min_m max_i ‖E_m G_i‖∞` at `σ = 0`.
    fn max_eta_scale(&self, loops: &[SegmentLoop], w: &Weights) -> f64 {
        // Normalised peaks (without the factor s), so nothing overflows: the true peak is
        // s·p and the scale 1/(s·p) is computed as (1/p)/s.
        let unit = Weights { s: 1.0, ..*w };
        let peak = |m: f64| peak_all(loops, &unit, w.q(m), 0.0);
        let p = match w.range() {
            None => peak(w.fixed()),
            Some((lo, hi)) => search_1d(lo, hi, false, peak).1,
        };
        if p > 0.0 && w.s > 0.0 { (1.0 / p) / w.s } else { f64::INFINITY }
    }

    /// The largest factor `s` such that the tight check certifies `(s·η1, s·η2)` (same
    /// class) at some `σ > 0`: `1 / min_mult max_i ‖E_mult G_i‖∞` at `σ = 0` (supremum, not
    /// attained). `None` when the nominal loop is unstable; `+∞` for a zero bound direction.
    pub fn max_uncertainty_scale(&self) -> Option<f64> {
        if self.nominal_failure().is_some() {
            return None;
        }
        let loops: Vec<SegmentLoop> = self.loops().map(|(_, s)| s).collect();
        Some(self.max_eta_scale(&loops, &Weights::new(&self.bound)))
    }

    /// The nominal loop's slowest decay rate `min_i (−max Re λ(A_i))` ([theory §5](crate::theory#5-the-tight-certificate): the
    /// tight `σ` can never exceed it).
    pub fn nominal_decay(&self) -> f64 {
        self.loops().map(|(_, s)| s.slowest_decay()).fold(f64::INFINITY, f64::min)
    }
}
